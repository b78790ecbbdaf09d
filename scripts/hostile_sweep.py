#!/usr/bin/env python3
"""Hostile-input acceptance sweep of the `emtrack` binary (issue 10, "Acceptance").

Usage: scripts/hostile_sweep.py [--bin target/release/emtrack] [--quick] [--only SECTION,...]
                                [--gb N] [--seed N]

Attacks the binary as a hostile user and client would and counts
  panics    exit 101 or "panicked" on stderr
  aborts    killed by a signal other than the one the sweep sent (or a hang: killed by the sweep)
  bad_exit  an exit status outside SPEC's 0/1/2, or 0 where the input was certainly invalid
  memory    max RSS above 64 MB on `solve`/`track`/`serve --input -` streams
  lost      poses not received (CRC-checked, counted) by a well-behaved OpenIGTLink client
Sections: text, stream, capture, toml, igtl, pipes, signals, memory (memory and the
multi-GB streams are skipped with --quick). Prints one line per finding and a summary;
exits 0 only when every count is 0. Standard library only; Linux (/usr/bin/time -v for RSS).
"""

import argparse
import os
import random
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time

MEMORY_LIMIT_KB = 64 * 1024
TIMEOUT_S = 60

COUNTS = {"runs": 0, "panics": 0, "aborts": 0, "bad_exit": 0, "memory": 0, "lost": 0}
FINDINGS = []


def finding(kind, what, detail=""):
    COUNTS[kind] += 1
    line = f"FINDING {kind}: {what}"
    if detail:
        line += f" -- {detail.strip()[:400]}"
    FINDINGS.append(line)
    print(line, flush=True)


def judge(what, rc, stderr, allowed=(0, 1, 2), sent_signal=None):
    """Counts one run. rc < 0: killed by signal -rc."""
    COUNTS["runs"] += 1
    text = stderr.decode("utf-8", "replace") if isinstance(stderr, bytes) else (stderr or "")
    if rc == 101 or "panicked" in text:
        finding("panics", what, text[-400:])
        return
    if rc is None:
        finding("aborts", what, "hung (killed after the timeout)")
        return
    if rc < 0:
        if sent_signal is not None and -rc == sent_signal:
            return
        finding("aborts", what, f"killed by signal {-rc}: {text[-300:]}")
        return
    if rc not in allowed:
        finding("bad_exit", what, f"exit {rc}, allowed {allowed}: {text[-300:]}")


def run(bin_path, args, stdin=b"", timeout=TIMEOUT_S, stdin_file=None):
    """Runs the binary; returns (rc or None on timeout, stdout, stderr)."""
    try:
        p = subprocess.Popen([bin_path] + args,
                             stdin=stdin_file if stdin_file is not None else subprocess.PIPE,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        out, err = p.communicate(None if stdin_file is not None else stdin, timeout=timeout)
        return p.returncode, out, err
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        return None, out, err


# ---------------------------------------------------------------------------------------
# Text inputs: solve, serve --input, calibrate three-point | points | hardware
# ---------------------------------------------------------------------------------------

GOOD = b"14025.3 -0 12974.1 11636.8 -2865.3 -6334.9 3028.2 11531.0 -1648.5\n"


def text_payloads(rng):
    m = lambda vals: (" ".join(vals) + "\n").encode()
    p = {
        "empty": b"",
        "only-newlines": b"\n" * 1000,
        "nan": m(["NaN"] * 9),
        "inf": m(["inf", "-inf", "1", "2", "3", "4", "5", "6", "7"]),
        "1e308": m(["1e308"] * 9),
        "pm1e308": m(["-1e308", "1e308"] * 4 + ["1e308"]),
        "1e400": m(["1e400"] * 9),
        "denormals": m(["4.9e-324"] * 9),
        "tiny": m(["1e-300"] * 9),
        "zeros": m(["0"] * 9),
        "neg-zeros": m(["-0"] * 9),
        "saturated": m(["250000"] * 9),
        "saturated-signs": m(["250000", "-250000", "250000"] * 3),
        "rank-one": m(["1", "2", "3", "2", "4", "6", "3", "6", "9"]),
        "bom": b"\xef\xbb\xbf" + GOOD,
        "bom-twice": b"\xef\xbb\xbf\xef\xbb\xbf" + GOOD,
        "crlf": GOOD.replace(b"\n", b"\r\n") * 3,
        "cr-only": GOOD.replace(b"\n", b"\r") * 3,
        "csv-header": b"s00,s01,s02,s10,s11,s12,s20,s21,s22\n" + GOOD.replace(b" ", b","),
        "solve-csv-header": b"line,r_m,alpha_deg,beta_deg\n" + GOOD,
        "empty-fields": b"1,,2,3,4,5,6,7,8,9\n",
        "eight": m(["1"] * 8),
        "ten": m(["1"] * 10),
        "json-good": b'{"s": [[1,2,3],[4,5,6],[7,8,10]]}\n',
        "json-truncated": b'{"s": [[1,2,3],[4,5,6],[7,8',
        "json-truncated-nl": b'{"s": [[1,2,3],[4,5,6],[7,8\n',
        "json-nested-deep": b"[" * 100000 + b"]" * 100000 + b"\n",
        "json-nested-obj": b'{"s":' * 50000 + b"1" + b"}" * 50000 + b"\n",
        "json-nested-s": b'{"s": ' + b"[" * 5000 + b"]" * 5000 + b"}\n",
        "json-wrong-types": b'{"s": "abc"}\n{"s": [[1,2,3],[4,5,6]]}\n{"s": null}\n',
        "json-huge-number": b'{"s": [[1e99999,2,3],[4,5,6],[7,8,9]]}\n',
        "json-nan-literal": b'{"s": [[NaN,2,3],[4,5,6],[7,8,9]]}\n',
        "json-points-bad": b'{"position_m": [1,2], "quat_wxyz": [0,0,0,0], "s": [[1,2,3],[4,5,6],[7,8,9]]}\n',
        "json-points-zero-quat": b'{"position_m": [0.3,0,0], "quat_wxyz": [0,0,0,0], "s": [[1,2,3],[4,5,6],[7,8,9]]}\n',
        "nul-bytes": b"\x00" * 100 + b"\n",
        "invalid-utf8": b"\xff\xfe\xfd 1 2 3\n",
        "utf16-bom": "1 2 3 4 5 6 7 8 9\n".encode("utf-16"),
        "long-number": (b"1" * 5000 + b" ") * 9 + b"\n",
        "huge-line-2MiB": b"1 " * (1 << 20) + b"\n",
        "huge-line-no-newline": b"9" * (3 << 20),
        "many-comments": b"# comment\n" * 10000 + GOOD,
        "hex-floats": m(["0x1p3"] * 9),
        "plus-signs": m(["+1"] * 9),
        "underscore": m(["1_000"] * 9),
    }
    for i in range(12):
        n = rng.choice([1, 17, 100, 4096, 70000])
        p[f"random-{i}"] = bytes(rng.getrandbits(8) for _ in range(n))
    for i in range(6):
        # Random printable-numeric soup: digits, signs, separators, exponents.
        alphabet = b"0123456789+-.eE, \t\n#[]{}\":sinfaNI"
        p[f"numeric-soup-{i}"] = bytes(rng.choice(alphabet) for _ in range(rng.choice([50, 3000])))
    return p


def sweep_text(bin_path, rng, tmp):
    payloads = text_payloads(rng)
    commands = {
        "solve": ["solve", "-"],
        "solve-closed-form-csv": ["solve", "--method", "closed-form", "--format", "csv", "-"],
        "solve-auto": ["solve", "--hemisphere", "auto", "-"],
        "serve-input": ["serve", "--listen", "127.0.0.1:0", "--input", "-", "--rate-hz", "0"],
        "three-point": ["calibrate", "three-point", "--a", "0.1", "--b", "0.2", "--output", "-", "-"],
        "points": ["calibrate", "points", "--output", "-", "-"],
        "hardware": ["calibrate", "hardware", "--output", "-", "-"],
    }
    for cname, args in commands.items():
        for pname, data in payloads.items():
            rc, out, err = run(bin_path, args, data)
            judge(f"text {cname} <{pname}>", rc, err)
            # Also as a file argument (not stdin) for the file-taking commands.
            if cname in ("solve", "three-point", "hardware") and pname in ("bom", "crlf", "huge-line-2MiB", "random-0"):
                path = os.path.join(tmp, f"in-{pname}")
                with open(path, "wb") as f:
                    f.write(data)
                rc, out, err = run(bin_path, args[:-1] + [path])
                judge(f"text {cname} file <{pname}>", rc, err)
    # Inputs that are not regular files.
    for cname, args in commands.items():
        for special in ("/", "/dev/null", "/nonexistent/x", "/proc/self/mem"):
            a = list(args)
            if cname.startswith("serve"):
                a[a.index("-")] = special
            else:
                a[-1] = special
            rc, out, err = run(bin_path, a, b"", timeout=20)
            judge(f"text {cname} path {special}", rc, err)


# ---------------------------------------------------------------------------------------
# Multi-GB streams and memory
# ---------------------------------------------------------------------------------------

def time_v(cmdline, timeout):
    """Runs a shell pipeline whose last stage is `/usr/bin/time -v emtrack …`; returns (rc, max RSS kB, stderr)."""
    try:
        p = subprocess.run(["bash", "-o", "pipefail", "-c", cmdline], capture_output=True, timeout=timeout)
    except subprocess.TimeoutExpired as e:
        return None, 0, (e.stderr or b"").decode("utf-8", "replace")
    err = p.stderr.decode("utf-8", "replace")
    rss = 0
    status = None
    for line in err.splitlines():
        if "Maximum resident set size" in line:
            rss = int(line.split(":")[1])
        if "Exit status:" in line:
            status = int(line.split(":")[1])
        if "Command terminated by signal" in line:
            status = -int(line.split()[-1])
    return status, rss, err


def sweep_stream(bin_path, gb, tmp):
    """Huge lines from a generator pipe (never newline-terminated), and GB streams of matrices."""
    E = bin_path
    gbytes = int(gb * (1 << 30)) // 12288 * 12288  # whole samples of 3 and of 1024 channels
    cases = [
        ("solve huge line from a pipe", f"head -c {gbytes} /dev/zero | tr '\\0' '1' | /usr/bin/time -v {E} solve - >/dev/null", (1,)),
        ("serve --input huge line", f"head -c {gbytes} /dev/zero | tr '\\0' '1' | /usr/bin/time -v {E} serve --listen 127.0.0.1:0 --input - >/dev/null", (1,)),
        ("three-point huge line", f"head -c {gbytes} /dev/zero | tr '\\0' '1' | /usr/bin/time -v {E} calibrate three-point --a 0.1 --b 0.2 --output - - >/dev/null", (1,)),
        ("points huge line", f"head -c {gbytes} /dev/zero | tr '\\0' '1' | /usr/bin/time -v {E} calibrate points --output - - >/dev/null", (1,)),
        ("hardware huge input", f"head -c {gbytes} /dev/zero | tr '\\0' 'a' | /usr/bin/time -v {E} calibrate hardware --output - - >/dev/null", (1,)),
        ("solve comment line huge", f"(printf '#'; head -c {gbytes} /dev/zero | tr '\\0' 'c') | /usr/bin/time -v {E} solve - >/dev/null", (0, 1)),
        ("solve blanks huge", f"head -c {gbytes} /dev/zero | tr '\\0' ' ' | /usr/bin/time -v {E} solve - >/dev/null", (0, 1)),
        ("solve newlines huge", f"head -c {gbytes} /dev/zero | tr '\\0' '\\n' | /usr/bin/time -v {E} solve - >/dev/null", (0,)),
        ("track raw zeros stream", f"head -c {gbytes} /dev/zero | /usr/bin/time -v {E} track --raw-f32 --channels 3 --sample-rate 100000 - >/dev/null", (0,)),
        ("track raw 0xff (NaN) stream", f"head -c {gbytes} /dev/zero | tr '\\0' '\\377' | /usr/bin/time -v {E} track --raw-f32 --channels 3 --sample-rate 100000 - >/dev/null", (0, 1)),
        ("track raw 1024 channels stream", f"head -c {gbytes} /dev/zero | /usr/bin/time -v {E} track --raw-f32 --channels 1024 --sample-rate 100000 - >/dev/null", (0,)),
        ("serve --capture raw zeros stream", f"head -c {gbytes} /dev/zero | /usr/bin/time -v {E} serve --listen 127.0.0.1:0 --capture - --raw-f32 --channels 3 --sample-rate 100000 --rate-hz 0 >/dev/null", (0,)),
        ("track WAV header then huge stream", f"(python3 -c \"import struct,sys; sys.stdout.buffer.write(b'RIFF'+struct.pack('<I',0xFFFFFFFF)+b'WAVEfmt '+struct.pack('<IHHIIHH',16,3,3,100000,1200000,12,32)+b'data'+struct.pack('<I',0xFFFFFFFF))\"; head -c {gbytes} /dev/zero) | /usr/bin/time -v {E} track - >/dev/null", (0,)),
    ]
    for what, cmd, allowed in cases:
        t0 = time.time()
        rc, rss, err = time_v(cmd, timeout=1800)
        judge(f"stream {what}", rc, err, allowed=allowed)
        print(f"  stream {what}: exit {rc}, max RSS {rss / 1024:.1f} MB, {time.time() - t0:.0f} s", flush=True)
        if rss > MEMORY_LIMIT_KB:
            finding("memory", f"stream {what}", f"max RSS {rss} kB")


def sweep_memory(bin_path, gb, tmp):
    """≥ 1 GB of valid input to solve, track and serve --input -; max RSS ≤ 64 MB."""
    E = bin_path
    gbytes = int(gb * (1 << 30)) // 12288 * 12288  # whole samples of 3 and of 1024 channels
    # One frame-aligned raw capture, repeated to a GB stream (the framing stays aligned).
    cap = os.path.join(tmp, "mem.f32")
    rc, out, err = run(E, ["simulate", "--capture", cap, "--raw-f32", "--count", "2000"])
    judge("memory simulate capture", rc, err, allowed=(0,))
    cap_bytes = os.path.getsize(cap)
    reps = max(1, gbytes // cap_bytes)
    mat = os.path.join(tmp, "mem.txt")
    rc, out, err = run(E, ["simulate", "--count", "20000"])
    with open(mat, "wb") as f:
        f.write(out)
    mat_reps = max(1, gbytes // len(out))
    cases = [
        ("solve 1 GB matrices (refined)", f"for i in $(seq {mat_reps}); do cat {mat}; done | /usr/bin/time -v {E} solve - >/dev/null"),
        ("solve 1 GB matrices (closed-form csv, auto)", f"for i in $(seq {mat_reps}); do cat {mat}; done | /usr/bin/time -v {E} solve --method closed-form --format csv --hemisphere auto - >/dev/null"),
        ("track 1 GB raw capture", f"for i in $(seq {reps}); do cat {cap}; done | /usr/bin/time -v {E} track --raw-f32 --channels 3 --sample-rate 100000 - >/dev/null"),
        ("serve --input - 1 GB matrices", f"for i in $(seq {mat_reps}); do cat {mat}; done | /usr/bin/time -v {E} serve --listen 127.0.0.1:0 --input - >/dev/null"),
        ("serve --capture - 1 GB raw", f"for i in $(seq {reps}); do cat {cap}; done | /usr/bin/time -v {E} serve --listen 127.0.0.1:0 --capture - --raw-f32 --channels 3 --sample-rate 100000 >/dev/null"),
    ]
    for what, cmd in cases:
        t0 = time.time()
        rc, rss, err = time_v(cmd, timeout=3600)
        judge(f"memory {what}", rc, err, allowed=(0,))
        print(f"  memory {what}: exit {rc}, max RSS {rss / 1024:.1f} MB, {time.time() - t0:.0f} s", flush=True)
        if rss > MEMORY_LIMIT_KB or rss == 0:
            finding("memory", what, f"max RSS {rss} kB")


# ---------------------------------------------------------------------------------------
# Corrupted captures: track and serve --capture, from files and from stdin
# ---------------------------------------------------------------------------------------

def wav_header(fmt=3, channels=3, rate=100000, bits=32, data_size=None, riff_size=None,
               fmt_size=16, extra=b"", n_bytes=0):
    block = channels * bits // 8
    fmt_body = struct.pack("<HHIIHH", fmt & 0xFFFF, channels & 0xFFFF, rate & 0xFFFFFFFF,
                           (rate * block) & 0xFFFFFFFF, block & 0xFFFF, bits & 0xFFFF)
    fmt_body = (fmt_body + b"\x00" * 64)[:max(fmt_size, 0)] if fmt_size != 16 else fmt_body
    data_size = n_bytes if data_size is None else data_size
    riff = 4 + 8 + len(fmt_body) + 8 + n_bytes + len(extra) if riff_size is None else riff_size
    return (b"RIFF" + struct.pack("<I", riff & 0xFFFFFFFF) + b"WAVE" + extra
            + b"fmt " + struct.pack("<I", fmt_size & 0xFFFFFFFF) + fmt_body
            + b"data" + struct.pack("<I", data_size & 0xFFFFFFFF))


def capture_payloads(rng, good_wav, good_raw):
    n = 600 * 3 * 4 * 4  # four frames of f32 samples
    body = good_wav[44:44 + n] if len(good_wav) > 44 + n else good_wav[44:]
    nan = struct.pack("<f", float("nan")) * (600 * 3 * 4)
    inf = struct.pack("<f", float("inf")) * (600 * 3 * 4)
    ninf = struct.pack("<f", float("-inf")) * (600 * 3 * 4)
    big = struct.pack("<f", 3.4e38) * (600 * 3 * 4)
    den = struct.pack("<f", 1e-45) * (600 * 3 * 4)
    wavs = {
        "good": good_wav,
        "0-channels": wav_header(channels=0, n_bytes=len(body)) + body,
        "65535-channels": wav_header(channels=65535, n_bytes=len(body)) + body,
        "1-channel": wav_header(channels=1, n_bytes=len(body)) + body,
        "rate-0": wav_header(rate=0, n_bytes=len(body)) + body,
        "rate-1": wav_header(rate=1, n_bytes=len(body)) + body,
        "rate-4e9": wav_header(rate=0xFFFFFFFF, n_bytes=len(body)) + body,
        "bits-0": wav_header(bits=0, n_bytes=len(body)) + body,
        "bits-7": wav_header(fmt=1, bits=7, n_bytes=len(body)) + body,
        "bits-64-float": wav_header(bits=64, n_bytes=len(body)) + body,
        "bits-65535": wav_header(bits=65535, n_bytes=len(body)) + body,
        "fmt-unknown": wav_header(fmt=0x55, n_bytes=len(body)) + body,
        "fmt-extensible-short": wav_header(fmt=0xFFFE, n_bytes=len(body)) + body,
        "fmt-size-0": wav_header(fmt_size=0, n_bytes=len(body)) + body,
        "fmt-size-huge": wav_header(fmt_size=0x7FFFFFF0, n_bytes=len(body)) + body,
        "fmt-size-odd": wav_header(fmt_size=17, n_bytes=len(body)) + body,
        "data-ffffffff": wav_header(data_size=0xFFFFFFFF, n_bytes=len(body)) + body,
        "data-7fffffff": wav_header(data_size=0x7FFFFFFF, n_bytes=len(body)) + body,
        "data-odd": wav_header(data_size=len(body) - 3, n_bytes=len(body)) + body,
        "data-0": wav_header(data_size=0, n_bytes=len(body)) + body,
        "riff-0": wav_header(riff_size=0, n_bytes=len(body)) + body,
        "riff-huge": wav_header(riff_size=0xFFFFFFFF, n_bytes=len(body)) + body,
        "junk-chunk-huge": wav_header(extra=b"JUNK" + struct.pack("<I", 0xFFFFFFF0), n_bytes=len(body)) + body,
        "junk-chunk-odd": wav_header(extra=b"LIST" + struct.pack("<I", 3) + b"abc", n_bytes=len(body)) + body,
        "no-data-chunk": good_wav[:36],
        "rifx": b"RIFX" + good_wav[4:],
        "rf64": b"RF64" + good_wav[4:],
        "nan-samples": wav_header(n_bytes=len(nan)) + nan,
        "inf-samples": wav_header(n_bytes=len(inf)) + inf,
        "neg-inf-samples": wav_header(n_bytes=len(ninf)) + ninf,
        "max-float-samples": wav_header(n_bytes=len(big)) + big,
        "denormal-samples": wav_header(n_bytes=len(den)) + den,
        "pcm16-sat": wav_header(fmt=1, bits=16, n_bytes=600 * 3 * 2 * 4) + b"\xff\x7f" * (600 * 3 * 4),
        "pcm24": wav_header(fmt=1, bits=24, n_bytes=600 * 3 * 3 * 4) + b"\xff\xff\x7f" * (600 * 3 * 4),
        "pcm32-min": wav_header(fmt=1, bits=32, n_bytes=600 * 3 * 4 * 4) + b"\x00\x00\x00\x80" * (600 * 3 * 4),
        "pcm8": wav_header(fmt=1, bits=8, n_bytes=600 * 3 * 4) + b"\xff" * (600 * 3 * 4),
        "empty": b"",
        "riff-only": b"RIFF",
    }
    for i in range(40):
        h = bytearray(good_wav[:44])
        for _ in range(rng.choice([1, 2, 4, 8])):
            h[rng.randrange(44)] = rng.getrandbits(8)
        wavs[f"random-header-{i}"] = bytes(h) + body
    for i in range(8):
        wavs[f"random-bytes-{i}"] = bytes(rng.getrandbits(8) for _ in range(rng.choice([3, 44, 5000])))
    raws = {
        "good": good_raw,
        "odd-length": good_raw[:len(good_raw) - 3],
        "one-byte": b"\x01",
        "nan": nan,
        "inf": inf,
        "max-float": big,
        "denormal": den,
        "random": bytes(rng.getrandbits(8) for _ in range(30000)),
        "wav-as-raw": good_wav,
    }
    return wavs, raws


def sweep_capture(bin_path, rng, tmp, quick):
    E = bin_path
    wav_path = os.path.join(tmp, "good.wav")
    raw_path = os.path.join(tmp, "good.f32")
    rc, _, err = run(E, ["simulate", "--capture", wav_path, "--count", "20"])
    judge("capture simulate wav", rc, err, allowed=(0,))
    rc, _, err = run(E, ["simulate", "--capture", raw_path, "--raw-f32", "--count", "20"])
    judge("capture simulate raw", rc, err, allowed=(0,))
    good_wav = open(wav_path, "rb").read()
    good_raw = open(raw_path, "rb").read()
    wavs, raws = capture_payloads(rng, good_wav, good_raw)
    # Truncated WAVs at sampled offsets (every offset in the header, a few hundred in all).
    offsets = list(range(0, 60)) + sorted(rng.sample(range(60, len(good_wav)), 40 if quick else 240))
    for off in offsets:
        wavs[f"truncated-at-{off}"] = good_wav[:off]
    raw_args = ["--raw-f32", "--channels", "3", "--sample-rate", "100000"]
    serve_base = ["serve", "--listen", "127.0.0.1:0", "--rate-hz", "0"]
    for name, data in wavs.items():
        path = os.path.join(tmp, "cap.wav")
        with open(path, "wb") as f:
            f.write(data)
        for how, args, stdin in (
            ("track file", ["track", path], b""),
            ("track stdin", ["track", "-"], data),
            ("serve file", serve_base + ["--capture", path], b""),
            ("serve stdin", serve_base + ["--capture", "-"], data),
        ):
            if quick and how.startswith("serve") and name.startswith("truncated-at-") and int(name.split("-")[-1]) % 7:
                continue
            rc, out, err = run(E, args, stdin)
            judge(f"capture {how} <{name}>", rc, err)
    for name, data in raws.items():
        path = os.path.join(tmp, "cap.f32")
        with open(path, "wb") as f:
            f.write(data)
        for how, args, stdin in (
            ("track raw file", ["track", path] + raw_args, b""),
            ("track raw stdin", ["track", "-"] + raw_args, data),
            ("serve raw file", serve_base + ["--capture", path] + raw_args, b""),
            ("serve raw stdin", serve_base + ["--capture", "-"] + raw_args, data),
        ):
            rc, out, err = run(E, args, stdin)
            judge(f"capture {how} <{name}>", rc, err)
    # Hostile framing flags.
    for flags in (
        ["--channels", "0"], ["--channels", "1025"], ["--channels", "4294967296"],
        ["--sample-rate", "0"], ["--sample-rate", "nan"], ["--sample-rate", "inf"], ["--sample-rate", "1e300"],
        ["--sample-rate", "-1"], ["--slot-samples", "0"], ["--slot-samples", "18446744073709551615"],
        ["--slot-samples", "4000000", "--channels", "1024"], ["--settle-samples", "200"],
        ["--settle-samples", "18446744073709551615"], ["--frame-offset", "18446744073709551615"],
        ["--carrier-hz", "0"], ["--carrier-hz", "nan"], ["--carrier-hz", "-10000"], ["--carrier-hz", "1e300"],
        ["--full-scale", "0"], ["--full-scale", "nan"], ["--full-scale", "-1"], ["--full-scale", "inf"],
        ["--noise-sigma", "nan"], ["--noise-sigma", "0"], ["--noise-sigma", "-1%"],
        ["--distortion-threshold", "nan"], ["--distortion-threshold", "-1"],
    ):
        args = ["--raw-f32", "--channels", "3", "--sample-rate", "100000"]
        # Later flags win in clap? No: duplicates are errors; so build a fresh list.
        base = {"--channels": "3", "--sample-rate": "100000"}
        extra = []
        i = 0
        while i < len(flags):
            if flags[i] in base:
                base[flags[i]] = flags[i + 1]
            else:
                extra += flags[i:i + 2]
            i += 2
        args = ["--raw-f32"] + [x for kv in base.items() for x in kv] + extra
        for how, a in (("track", ["track", raw_path] + args), ("serve", serve_base + ["--capture", raw_path] + args)):
            rc, out, err = run(E, a, b"")
            judge(f"capture {how} flags {' '.join(flags)}", rc, err)
            if rc == 0 and flags[0] in ("--channels", "--sample-rate", "--slot-samples", "--carrier-hz", "--full-scale") and flags[1] in ("0", "nan", "-1", "inf", "-10000"):
                finding("bad_exit", f"capture {how} flags {' '.join(flags)} accepted", err.decode()[-200:])


# ---------------------------------------------------------------------------------------
# Malformed TOML: --gains, --coils, calibrate hardware
# ---------------------------------------------------------------------------------------

HARDWARE = open(os.path.join(os.path.dirname(__file__), "..", "docs", "hardware.example.toml")).read() \
    if os.path.exists(os.path.join(os.path.dirname(__file__), "..", "docs", "hardware.example.toml")) else ""
COILS = open(os.path.join(os.path.dirname(__file__), "..", "docs", "coils-nominal.toml")).read() \
    if os.path.exists(os.path.join(os.path.dirname(__file__), "..", "docs", "coils-nominal.toml")) else ""


def toml_gains_payloads():
    g = "[[299.76, 356.78, 400.54], [308.91, 367.66, 412.76], [316.12, 376.25, 422.40]]"
    return {
        "good": f"gains = {g}\n",
        "bom": f"\ufeffgains = {g}\n",
        "missing": "x = 1\n",
        "empty": "",
        "string": 'gains = "paper"\n',
        "int-matrix": "gains = [[1, 2, 3], [4, 5, 6], [7, 8, 10]]\n",
        "2x3": "gains = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]\n",
        "4x3": "gains = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0], [1.0, 1.0, 1.0]]\n",
        "3x4": "gains = [[1.0, 2.0, 3.0, 4.0], [4.0, 5.0, 6.0, 7.0], [7.0, 8.0, 9.0, 1.0]]\n",
        "flat-9": "gains = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]\n",
        "nan": "gains = [[nan, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]]\n",
        "inf": "gains = [[inf, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]]\n",
        "zeros": "gains = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]\n",
        "negative": "gains = [[-1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]]\n",
        "huge": "gains = [[1e308, 1e308, 1e308], [1e308, 1e308, 1e308], [1e308, 1e308, 1e308]]\n",
        "tiny": "gains = [[1e-308, 1e-308, 1e-308], [1e-308, 1e-308, 1e-308], [1e-308, 1e-308, 1e-308]]\n",
        "huge-int": "gains = [[99999999999999999999, 2, 3], [4, 5, 6], [7, 8, 9]]\n",
        "mixed-types": 'gains = [[1.0, "2", 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]]\n',
        "table": "[gains]\na = 1\n",
        "offset-bad": f"gains = {g}\ntransmitter_offset_m = [1, 2]\n",
        "offset-nan": f"gains = {g}\ntransmitter_offset_m = [nan, 0, 0]\n",
        "offset-huge": f"gains = {g}\ntransmitter_offset_m = [1e308, 0, 0]\n",
        "offset-string": f'gains = {g}\ntransmitter_offset_m = "0"\n',
        "phase-bad": f"gains = {g}\nreceiver_phase_deg = [nan, 1]\n",
        "phase-huge": f"gains = {g}\nreceiver_phase_deg = [1e308, 0, 0]\ntransmitter_phase_deg = [inf, 0, 0]\n",
        "dup-key": f"gains = {g}\ngains = {g}\n",
        "syntax": "gains = [[1, 2, 3\n",
        "deep": "gains = " + "[" * 10000 + "]" * 10000 + "\n",
        "binary": "\x00\x01\x02gains",
        "hardware-file": HARDWARE,
        "coils-file": COILS,
    }


def toml_coils_payloads():
    p = {
        "good": COILS,
        "empty": "",
        "garbage": "[[[",
        "deep": "a = " + "[" * 10000 + "]" * 10000 + "\n",
    }
    # Mutations of the nominal coil file: every number → NaN, huge, string; arrays lengthened.
    import re
    nums = [m for m in re.finditer(r"(?<![\w.])-?\d+(\.\d+)?([eE][-+]?\d+)?", COILS)]
    for i, m in enumerate(nums[:40]):
        for tag, rep in (("nan", "nan"), ("inf", "inf"), ("huge", "1e308"), ("str", '"x"'), ("zero", "0.0"), ("neg", "-1e300")):
            p[f"num{i}-{tag}"] = COILS[:m.start()] + rep + COILS[m.end():]
    p["axis-4"] = re.sub(r"axis\s*=\s*\[([^\]]*)\]", r"axis = [\1, 1.0]", COILS, count=1)
    p["axis-2"] = re.sub(r"axis\s*=\s*\[[^\]]*\]", "axis = [1.0, 0.0]", COILS, count=1)
    p["axis-zero"] = re.sub(r"axis\s*=\s*\[[^\]]*\]", "axis = [0.0, 0.0, 0.0]", COILS, count=1)
    p["no-tables"] = "\n".join(l for l in COILS.splitlines() if not l.startswith("["))
    return p


def toml_hardware_payloads():
    import re
    p = {"good": HARDWARE, "empty": "", "garbage": "[[[", "missing-receivers": HARDWARE.split("[[receiver]]")[0],
         "two-transmitters": HARDWARE.replace("[[transmitter]]", "[[transmitter]]", 2).split("[[transmitter]]")[0] + "[[transmitter]]\nturns = 1\narea_m2 = 1.0\ncurrent_a = 1.0\n" * 2 + "[[receiver]]" + HARDWARE.split("[[receiver]]", 1)[1],
         "four-receivers": HARDWARE + "[[receiver]]\nturns = 1\narea_m2 = 1.0\namplifier_gain = 1.0\n",
         "deep": "carrier_hz = " + "[" * 10000 + "]" * 10000 + "\n",
         "bom": "\ufeff" + HARDWARE}
    # Values of keys only (not the numbers in comments).
    nums = \
        [m for m in re.finditer(r"(?m)^[a-z_0-9]+ *= *([-\d.e+]+)", HARDWARE)]
    for i, m in enumerate(nums):
        for tag, rep in (("nan", "nan"), ("inf", "inf"), ("huge", "1e308"), ("str", '"x"'), ("zero", "0"), ("neg", "-1"), ("bigint", "9223372036854775807"), ("tiny", "1e-320")):
            p[f"num{i}-{tag}"] = HARDWARE[:m.start(1)] + rep + HARDWARE[m.end(1):]
    return p


def sweep_toml(bin_path, tmp):
    E = bin_path
    mat = os.path.join(tmp, "m.txt")
    rc, out, err = run(E, ["simulate", "--count", "3"])
    open(mat, "wb").write(out)
    cap = os.path.join(tmp, "t.wav")
    run(E, ["simulate", "--capture", cap, "--count", "3"])
    path = os.path.join(tmp, "x.toml")
    for name, text in toml_gains_payloads().items():
        open(path, "w", encoding="utf-8", errors="surrogateescape").write(text)
        for how, args in (("solve --gains", ["solve", "--gains", path, mat]),
                          ("track --gains", ["track", cap, "--gains", path]),
                          ("serve --gains", ["serve", "--listen", "127.0.0.1:0", "--rate-hz", "0", "--count", "3", "--gains", path]),
                          ("simulate --gains", ["simulate", "--gains", path, "--count", "2"]),
                          ("calibrate hardware (gains file)", ["calibrate", "hardware", "--output", "-", path])):
            rc, out, err = run(E, args)
            judge(f"toml {how} <{name}>", rc, err)
            if rc == 0 and name in ("missing", "empty", "string", "2x3", "4x3", "3x4", "nan", "inf", "syntax", "deep", "binary", "offset-bad", "offset-nan", "offset-string", "mixed-types") and how != "calibrate hardware (gains file)":
                finding("bad_exit", f"toml {how} <{name}> accepted (exit 0)", err.decode()[-200:])
    for name, text in toml_coils_payloads().items():
        open(path, "w").write(text)
        for how, args in (("solve --coils", ["solve", "--model", "characterized", "--coils", path, mat]),
                          ("simulate --coils", ["simulate", "--coils", path, "--count", "2"]),
                          ("track --coils", ["track", cap, "--model", "characterized", "--coils", path])):
            rc, out, err = run(E, args)
            judge(f"toml {how} <{name}>", rc, err)
    for name, text in toml_hardware_payloads().items():
        open(path, "w").write(text)
        rc, out, err = run(E, ["calibrate", "hardware", "--output", "-", path])
        judge(f"toml calibrate hardware <{name}>", rc, err)
        if rc == 0 and any(t in name for t in ("nan", "inf", "str", "garbage", "missing", "two-", "four-", "deep", "empty")):
            finding("bad_exit", f"toml calibrate hardware <{name}> accepted (exit 0)", out.decode()[-200:])
        rc, out, err = run(E, ["calibrate", "hardware", "--output", "-", "-"], text.encode("utf-8", "surrogateescape"))
        judge(f"toml calibrate hardware stdin <{name}>", rc, err)


# ---------------------------------------------------------------------------------------
# OpenIGTLink: garbage and oversize clients while a good client counts every pose
# ---------------------------------------------------------------------------------------

def _crc64_table():
    poly = 0x42F0E1EBA9EA3693
    table = []
    for i in range(256):
        c = i << 56
        for _ in range(8):
            c = ((c << 1) ^ poly) if c & (1 << 63) else (c << 1)
            c &= 0xFFFFFFFFFFFFFFFF
        table.append(c)
    return table


CRC_TABLE = _crc64_table()


def crc64(data):
    c = 0
    for b in data:
        c = CRC_TABLE[((c >> 56) ^ b) & 0xFF] ^ ((c << 8) & 0xFFFFFFFFFFFFFFFF)
    return c


def igtl_message(type_name, device, body, version=1, body_size=None, crc=None):
    h = struct.pack(">H12s20sQQQ", version, type_name.encode(), device.encode(), 0,
                    len(body) if body_size is None else body_size,
                    crc64(body) if crc is None else crc)
    return h + body


def recv_exact(sock, n):
    buf = bytearray()
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return bytes(buf)


def good_client(addr, result, stop):
    """Reads every message, checks header, CRC and TRANSFORM body; counts poses."""
    s = socket.create_connection(addr)
    result["connected"] = True
    s.settimeout(60)
    count = bad = 0
    last_ts = 0
    non_increasing = 0
    try:
        while True:
            h = recv_exact(s, 58)
            if h is None:
                break
            version, tname, dev, ts, size, crc = struct.unpack(">H12s20sQQQ", h)
            body = recv_exact(s, size) if size < (1 << 20) else None
            if body is None or version != 1 or crc64(body) != crc:
                bad += 1
                break
            if tname.rstrip(b"\0") == b"TRANSFORM":
                floats = struct.unpack(">12f", body)
                if size != 48 or any(f != f for f in floats):
                    bad += 1
                count += 1
                if ts <= last_ts:
                    non_increasing += 1
                last_ts = ts
    except OSError as e:
        result["error"] = str(e)
    result.update(count=count, bad=bad, non_increasing=non_increasing)
    s.close()


def attacker(addr, kind, stop, rng, stats):
    while not stop.is_set():
        try:
            s = socket.create_connection(addr, timeout=5)
            if kind == "random":
                s.sendall(bytes(rng.getrandbits(8) for _ in range(rng.choice([1, 57, 58, 1000, 65536]))))
            elif kind == "huge-header":
                s.sendall(igtl_message("TRANSFORM", "x", b"", body_size=1 << 63))
                s.sendall(b"\0" * 4096)
            elif kind == "huge-header-2^64-1":
                s.sendall(igtl_message("STRING", "x", b"", body_size=(1 << 64) - 1))
            elif kind == "stall":
                s.sendall(igtl_message("GET_STATUS", "x", b"", body_size=1000)[:58] + b"\0" * 10)
                time.sleep(rng.uniform(0.5, 3))
            elif kind == "partial-header":
                s.sendall(b"\x00\x01TRANS")
                time.sleep(rng.uniform(0.5, 3))
            elif kind == "churn":
                pass  # connect and close at once
            elif kind == "never-read":
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
                time.sleep(rng.uniform(1, 4))
            elif kind == "get-flood":
                msgs = b"".join(igtl_message(t, "", b"") for t in ("GET_STATUS", "GET_TRANSFORM", "GET_CAPABIL", "GET_POINT", "STT_TDATA", "GET_TDATA", "STP_TDATA", "GET_IMAGE"))
                s.settimeout(0.2)
                for _ in range(200):
                    s.sendall(msgs)
                    try:
                        while s.recv(65536):
                            pass
                    except (socket.timeout, BlockingIOError):
                        pass
            elif kind == "bad-crc":
                s.sendall(igtl_message("STRING", "x", b"\0\3\0\5hello", crc=1) * 100)
            elif kind == "version-9":
                s.sendall(igtl_message("STATUS", "x", b"\0" * 30, version=9) * 10)
            s.close()
            stats[kind] = stats.get(kind, 0) + 1
        except OSError:
            stats[kind + "-oserror"] = stats.get(kind + "-oserror", 0) + 1
            time.sleep(0.01)


def start_serve(bin_path, args):
    p = subprocess.Popen([bin_path, "serve", "--listen", "127.0.0.1:0"] + args,
                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    log = []
    addr_box = {}
    ready = threading.Event()

    def pump():
        for line in p.stderr:
            line = line.decode("utf-8", "replace").rstrip("\n")
            log.append(line)
            if "listening on " in line and not ready.is_set():
                a = line.split("listening on ")[1].split(",")[0].split()[0]
                host, port = a.rsplit(":", 1)
                addr_box["addr"] = (host, int(port))
                ready.set()
    t = threading.Thread(target=pump, daemon=True)
    t.start()
    ready.wait(20)
    return p, addr_box.get("addr"), log, t


def sweep_igtl(bin_path, rng, quick):
    scenarios = [
        ("demo paced", ["--rate-hz", "200", "--count", "1500" if quick else "6000"]),
        ("demo unpaced", ["--rate-hz", "0", "--count", "20000" if quick else "100000"]),
    ]
    kinds = ["random", "huge-header", "huge-header-2^64-1", "stall", "partial-header", "churn",
             "never-read", "get-flood", "bad-crc", "version-9"]
    for name, args in scenarios:
        count = int(args[args.index("--count") + 1])
        p, addr, log, pump = start_serve(bin_path, ["--wait-clients", "1", "--client-queue", "100000"] + args)
        if addr is None:
            finding("aborts", f"igtl {name}: no address", "\n".join(log[-5:]))
            p.kill()
            continue
        result, stop = {}, threading.Event()
        g = threading.Thread(target=good_client, args=(addr, result, stop))
        g.start()
        time.sleep(0.2)
        stats = {}
        attackers = [threading.Thread(target=attacker, args=(addr, k, stop, random.Random(rng.random()), stats), daemon=True)
                     for k in kinds for _ in range(2 if k in ("churn", "never-read", "stall") else 1)]
        for a in attackers:
            a.start()
        g.join(600)
        stop.set()
        try:
            rc = p.wait(60)
        except subprocess.TimeoutExpired:
            p.kill()
            rc = None
        pump.join(5)
        text = "\n".join(log)
        judge(f"igtl {name}", rc, text, allowed=(0,))
        got = result.get("count", 0)
        print(f"  igtl {name}: good client got {got}/{count} poses, bad {result.get('bad')}, "
              f"non-increasing timestamps {result.get('non_increasing')}, attacks {sum(v for k, v in stats.items() if 'oserror' not in k)} "
              f"({', '.join(f'{k}={v}' for k, v in sorted(stats.items()))}); exit {rc}", flush=True)
        if got != count or result.get("bad"):
            finding("lost", f"igtl {name}", f"got {got} of {count}, bad {result.get('bad')}, {result.get('error')}; log tail: {' | '.join(log[-4:])}")
        if result.get("non_increasing"):
            finding("lost", f"igtl {name}: timestamps not increasing", str(result.get("non_increasing")))
    # Thousands of connects (and a few thousand GET_STATUS) against a serve with a tiny client cap.
    p, addr, log, pump = start_serve(bin_path, ["--wait-clients", "1", "--max-clients", "4", "--rate-hz", "100", "--count", "1000"])
    if addr:
        result = {}
        g = threading.Thread(target=good_client, args=(addr, result, None))
        g.start()
        time.sleep(0.2)
        n = 0
        t0 = time.time()
        while g.is_alive() and n < (1000 if quick else 5000):
            try:
                s = socket.create_connection(addr, timeout=2)
                if n % 3 == 0:
                    s.sendall(igtl_message("GET_STATUS", "", b""))
                s.close()
                n += 1
            except OSError:
                time.sleep(0.005)
        g.join(120)
        try:
            rc = p.wait(60)
        except subprocess.TimeoutExpired:
            p.kill()
            rc = None
        judge("igtl thousands of connects", rc, "\n".join(log), allowed=(0,))
        print(f"  igtl thousands of connects: {n} connects in {time.time() - t0:.1f} s, good client got {result.get('count')}/1000", flush=True)
        if result.get("count") != 1000 or result.get("bad"):
            finding("lost", "igtl thousands of connects", f"got {result.get('count')} of 1000")


# ---------------------------------------------------------------------------------------
# Closed pipes and signals
# ---------------------------------------------------------------------------------------

def every_command(tmp, bin_path):
    mat = os.path.join(tmp, "p.txt")
    cap = os.path.join(tmp, "p.wav")
    three = os.path.join(tmp, "three.txt")
    pts = os.path.join(tmp, "pts.jsonl")
    out, _ = subprocess.Popen([bin_path, "simulate", "--count", "200000"], stdout=subprocess.PIPE).communicate()
    open(mat, "wb").write(out)
    subprocess.run([bin_path, "simulate", "--capture", cap, "--count", "3000"], capture_output=True)
    out = subprocess.run([bin_path, "calibrate", "simulate-three-point", "--a", "0.1", "--b", "0.2", "--offset", "0.01,0.02,0.03"], capture_output=True).stdout
    open(three, "wb").write(out)
    out = subprocess.run([bin_path, "calibrate", "simulate-points", "--count", "50"], capture_output=True).stdout
    open(pts, "wb").write(out)
    hw = os.path.join(os.path.dirname(__file__), "..", "docs", "hardware.example.toml")
    return {
        "(none)": [],
        "demo": ["demo"],
        "paper": ["paper"],
        "paper --json": ["paper", "--json"],
        "simulate": ["simulate", "--count", "1000000"],
        "simulate jsonl": ["simulate", "--format", "jsonl", "--count", "1000000"],
        "simulate capture -": ["simulate", "--capture", "-", "--raw-f32", "--count", "100000"],
        "solve": ["solve", mat],
        "solve csv": ["solve", "--format", "csv", mat],
        "track": ["track", cap],
        "evaluate": ["evaluate"],
        "evaluate --json": ["evaluate", "--json"],
        "bench": ["bench"],
        "bench --json": ["bench", "--json"],
        "three-point -": ["calibrate", "three-point", "--a", "0.1", "--b", "0.2", "--output", "-", three],
        "points -": ["calibrate", "points", "--output", "-", pts],
        "hardware -": ["calibrate", "hardware", "--output", "-", hw],
        "simulate-three-point": ["calibrate", "simulate-three-point", "--a", "0.1", "--b", "0.2", "--offset", "0.01,0.02,0.03"],
        "simulate-points": ["calibrate", "simulate-points", "--count", "100000"],
        "study": ["calibrate", "study"],
        "help": ["help"],
        "--help": ["solve", "--help"],
        "--version": ["--version"],
    }


def sweep_pipes(bin_path, tmp, quick):
    cmds = every_command(tmp, bin_path)
    for name, args in cmds.items():
        if quick and name in ("study", "evaluate", "evaluate --json", "bench", "bench --json"):
            continue
        # stdout closed after the first byte (`| head -c 1`), and closed before the start.
        for how in ("head -c1", "closed at start"):
            r, w = os.pipe()
            p = subprocess.Popen([bin_path] + args, stdin=subprocess.DEVNULL, stdout=w, stderr=subprocess.PIPE)
            os.close(w)
            if how == "head -c1":
                os.read(r, 1)
            os.close(r)
            try:
                _, err = p.communicate(timeout=600)
                rc = p.returncode
            except subprocess.TimeoutExpired:
                p.kill()
                _, err = p.communicate()
                rc = None
            judge(f"pipes stdout {how}: {name}", rc, err, allowed=(0,))
        # stdin closed (fd 0 not open at all) for the stdin readers.
    for name, args in (("solve", ["solve", "-"]), ("track raw", ["track", "-", "--raw-f32", "--channels", "3", "--sample-rate", "100000"]),
                       ("track wav", ["track", "-"]), ("three-point", ["calibrate", "three-point", "--a", "0.1", "--b", "0.2", "--output", "-", "-"]),
                       ("points", ["calibrate", "points", "--output", "-", "-"]), ("hardware", ["calibrate", "hardware", "--output", "-", "-"]),
                       ("serve input", ["serve", "--listen", "127.0.0.1:0", "--input", "-"]),
                       ("serve capture", ["serve", "--listen", "127.0.0.1:0", "--capture", "-", "--raw-f32", "--channels", "3", "--sample-rate", "100000"])):
        for how, kw in (("fd 0 closed", dict(stdin=None, preexec_fn=lambda: os.close(0))),
                        ("/dev/null", dict(stdin=subprocess.DEVNULL)),
                        ("stdout /dev/full", dict(stdin=subprocess.DEVNULL, stdout=open("/dev/full", "wb")))):
            if "stdout" not in kw:
                kw["stdout"] = subprocess.PIPE
            p = subprocess.Popen([bin_path] + args, stderr=subprocess.PIPE, **kw)
            try:
                _, err = p.communicate(timeout=60)
                rc = p.returncode
            except subprocess.TimeoutExpired:
                p.kill()
                _, err = p.communicate()
                rc = None
            judge(f"pipes stdin {how}: {name}", rc, err)
    # stdout to /dev/full for every command: an error (1), never a panic.
    for name, args in cmds.items():
        if name in ("study", "evaluate", "evaluate --json", "bench", "bench --json") and quick:
            continue
        with open("/dev/full", "wb") as full:
            p = subprocess.Popen([bin_path] + args, stdin=subprocess.DEVNULL, stdout=full, stderr=subprocess.PIPE)
            try:
                _, err = p.communicate(timeout=600)
                rc = p.returncode
            except subprocess.TimeoutExpired:
                p.kill()
                _, err = p.communicate()
                rc = None
        judge(f"pipes stdout /dev/full: {name}", rc, err, allowed=(1,) if name not in ("help", "--help", "--version") else (0, 1, 2))


def sweep_signals(bin_path, rng, tmp, quick):
    """SIGINT, SIGTERM and SIGPIPE at random moments to every long-running command.

    The binary is started directly (its stdin fed by a generator process, when it reads
    one), so its own exit status is judged: exit 0/1 after a handled signal, or killed
    by the very signal sent. SIGPIPE is ignored by Rust programs: the run goes on, and
    the sweep then stops it with SIGTERM."""
    E = bin_path
    cap = os.path.join(tmp, "sig.wav")
    subprocess.run([E, "simulate", "--capture", cap, "--count", "2000"], capture_output=True)
    raw = os.path.join(tmp, "sig.f32")
    subprocess.run([E, "simulate", "--capture", raw, "--raw-f32", "--count", "2000"], capture_output=True)
    mat = os.path.join(tmp, "sig.txt")
    open(mat, "wb").write(subprocess.run([E, "simulate", "--count", "2000"], capture_output=True).stdout)
    pts = os.path.join(tmp, "sig-points.jsonl")
    open(pts, "wb").write(subprocess.run([E, "calibrate", "simulate-points", "--count", "2000"], capture_output=True).stdout)
    forever = lambda path: f"while cat {path}; do :; done"
    rawargs = ["--raw-f32", "--channels", "3", "--sample-rate", "100000"]
    serve = ["serve", "--listen", "127.0.0.1:0"]
    long_running = {
        "demo": (None, ["demo"]),
        "evaluate": (None, ["evaluate"]),
        "study": (None, ["calibrate", "study"]),
        "bench": (None, ["bench"]),
        "simulate": (None, ["simulate", "--count", "100000000"]),
        "simulate capture": (None, ["simulate", "--capture", "-", "--raw-f32", "--count", "10000000"]),
        "solve stream": (forever(mat), ["solve", "-"]),
        "points stream": (forever(pts), ["calibrate", "points", "--output", "-", "-"]),
        "track raw stream": (forever(raw), ["track", "-"] + rawargs),
        "track file": (None, ["track", cap]),
        "serve demo": (None, serve),
        "serve demo unpaced": (None, serve + ["--rate-hz", "0"]),
        "serve input stream": (forever(mat), serve + ["--input", "-"]),
        "serve input idle": ("sleep 600", serve + ["--input", "-"]),
        "serve capture stream": (forever(raw), serve + ["--capture", "-"] + rawargs),
        "serve capture idle": ("sleep 600", serve + ["--capture", "-"] + rawargs),
        "serve capture wav idle": ("sleep 600", serve + ["--capture", "-"]),
        "serve capture file loop": (None, serve + ["--capture", cap, "--loop"]),
        "serve wait-clients": (None, serve + ["--wait-clients", "1"]),
        "track igtl": (forever(raw), ["track", "-", "--igtl", "127.0.0.1:0"] + rawargs),
        "solve idle": ("sleep 600", ["solve", "-"]),
        "track idle": ("sleep 600", ["track", "-"] + rawargs),
    }
    reps = 2 if quick else 5
    # SIGINT back to its default in the children: a sweep started in the background
    # (`&`) would pass on an ignored SIGINT, as a shell does to background jobs.
    dfl = lambda: signal.signal(signal.SIGINT, signal.SIG_DFL)
    for name, (gen, args) in long_running.items():
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGPIPE):
            for _ in range(reps):
                g = None
                if gen:
                    g = subprocess.Popen(["bash", "-c", gen], stdout=subprocess.PIPE, stdin=subprocess.DEVNULL,
                                         start_new_session=True)
                p = subprocess.Popen([E] + args, stdin=g.stdout if g else subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, preexec_fn=dfl)
                if g:
                    g.stdout.close()
                err_box = []
                t = threading.Thread(target=lambda: err_box.append(p.stderr.read()), daemon=True)
                t.start()
                time.sleep(rng.uniform(0.05, 1.5))
                sent = sig
                if p.poll() is None:
                    p.send_signal(sig)
                    if sig == signal.SIGPIPE:
                        time.sleep(0.3)
                        if p.poll() is None:
                            p.send_signal(signal.SIGTERM)
                        sent = signal.SIGTERM
                    what = f"signals {name} {sig.name}"
                else:
                    what = f"signals {name} (ended before {sig.name})"
                try:
                    rc = p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
                    rc = None
                t.join(5)
                judge(what, rc, err_box[0] if err_box else b"", sent_signal=sent)
                if g:
                    try:
                        os.killpg(g.pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                    g.wait()


def main():
    ap = argparse.ArgumentParser()
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--bin", default=os.path.join(here, "..", "target", "release", "emtrack"))
    ap.add_argument("--quick", action="store_true", help="smaller samples; no multi-GB streams")
    ap.add_argument("--only", default="", help="comma-separated sections")
    ap.add_argument("--gb", type=float, default=2.0, help="size of the huge streams, GiB")
    ap.add_argument("--seed", type=int, default=10)
    a = ap.parse_args()
    bin_path = os.path.abspath(a.bin)
    rng = random.Random(a.seed)
    only = set(filter(None, a.only.split(",")))
    sections = ["text", "capture", "toml", "pipes", "signals", "igtl"] + ([] if a.quick else ["stream", "memory"])
    if only:
        sections = [s for s in sections if s in only] + [s for s in only if s not in sections]
    t0 = time.time()
    with tempfile.TemporaryDirectory(prefix="emtrack-sweep-") as tmp:
        for s in sections:
            ts = time.time()
            print(f"== {s}", flush=True)
            if s == "text":
                sweep_text(bin_path, rng, tmp)
            elif s == "capture":
                sweep_capture(bin_path, rng, tmp, a.quick)
            elif s == "toml":
                sweep_toml(bin_path, tmp)
            elif s == "pipes":
                sweep_pipes(bin_path, tmp, a.quick)
            elif s == "signals":
                sweep_signals(bin_path, rng, tmp, a.quick)
            elif s == "igtl":
                sweep_igtl(bin_path, rng, a.quick)
            elif s == "stream":
                sweep_stream(bin_path, a.gb, tmp)
            elif s == "memory":
                sweep_memory(bin_path, max(1.0, a.gb / 2), tmp)
            print(f"   ({time.time() - ts:.0f} s, {COUNTS['runs']} runs so far)", flush=True)
    print(f"SUMMARY runs={COUNTS['runs']} panics={COUNTS['panics']} aborts={COUNTS['aborts']} "
          f"bad_exit={COUNTS['bad_exit']} memory={COUNTS['memory']} lost={COUNTS['lost']} "
          f"({time.time() - t0:.0f} s)")
    return 0 if all(v == 0 for k, v in COUNTS.items() if k != "runs") else 1


if __name__ == "__main__":
    sys.exit(main())
