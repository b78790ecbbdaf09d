"""Shared fixtures: the repository, the ILEMT data and the `emtrack` command line that
the Python results are checked against (EMTRACK_BIN, else target/debug/emtrack, else
target/release/emtrack; .ci/run builds target/debug/emtrack first)."""

import json
import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]
ILEMT = REPO.parent / "shared" / "data" / "ilemt"


def _cli() -> Path:
    env = os.environ.get("EMTRACK_BIN")
    if env:
        return Path(env)
    for profile in ("debug", "release"):
        p = REPO / "target" / profile / "emtrack"
        if p.exists():
            return p
    raise RuntimeError(
        "no emtrack binary: run `cargo build --bin emtrack` or set EMTRACK_BIN"
    )


@pytest.fixture(scope="session")
def cli():
    """Runs `emtrack ARGS…`: (exit status, stdout, stderr)."""
    exe = _cli()

    def run(*args, stdin: str = ""):
        p = subprocess.run(
            [str(exe), *map(str, args)],
            input=stdin,
            capture_output=True,
            text=True,
            timeout=600,
        )
        return p.returncode, p.stdout, p.stderr

    return run


def json_lines(text: str):
    return [json.loads(line) for line in text.splitlines() if line.strip()]
