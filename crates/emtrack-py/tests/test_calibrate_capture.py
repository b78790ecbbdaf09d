"""Calibrations, files, the capture chain and the streaming tracker, against the command
line, and the shared ILEMT stage records (data emtrack did not generate) round-tripped
through Python."""

import json
import re

import numpy as np
import pytest

import emtrack
from conftest import ILEMT, REPO, json_lines


def without_created(toml_text):
    """A calibration file without its creation time (the only key that differs)."""
    return re.sub(r'(?m)^created = ".*"\n', "", toml_text)


def test_three_point_writes_the_cli_file(cli, tmp_path):
    code, text, err = cli("calibrate", "simulate-three-point", "--a", "0.2", "--b", "0.3", "--offset", "0.05,0.03,0.04")
    assert code == 0, err
    (tmp_path / "p.txt").write_text(text)
    code, _, err = cli("calibrate", "three-point", "--a", "0.2", "--b", "0.3", tmp_path / "p.txt", "--output", tmp_path / "cli.toml")
    assert code == 0, err
    rows = [l for l in text.splitlines() if l.strip() and not l.startswith("#")]
    s = np.array([[float(v) for v in re.split(r"[ ,]+", l.strip())] for l in rows]).reshape(3, 3, 3)
    cal = emtrack.calibrate_three_point(s, 0.2, 0.3, source=str(tmp_path / "p.txt"))
    assert without_created(cal.to_toml()) == without_created((tmp_path / "cli.toml").read_text())
    assert np.allclose(cal.transmitter_offset_m, [0.05, 0.03, 0.04], atol=1e-9)
    # The object solve takes, and the file it saves loads back the same.
    cal.save(tmp_path / "py.toml")
    again = emtrack.load_calibration(tmp_path / "py.toml")
    assert np.array_equal(again.gains, cal.gains)
    with pytest.raises(ValueError, match="three signal matrices"):
        emtrack.calibrate_three_point(s[:2], 0.2, 0.3)
    with pytest.raises(emtrack.EmtrackError, match="three-point"):
        emtrack.calibrate_three_point(np.zeros((3, 3, 3)), 0.2, 0.3)


def test_points_calibration_equals_the_cli(cli, tmp_path):
    code, text, err = cli("calibrate", "simulate-points", "--count", "40", "--noise", "0.1%", "--seed", "4")
    assert code == 0, err
    (tmp_path / "pts.jsonl").write_text(text)
    code, _, err = cli("calibrate", "points", tmp_path / "pts.jsonl", "-o", tmp_path / "cli.toml")
    assert code == 0, err
    recs = json_lines(text)
    p = np.array([r["position_m"] for r in recs])
    q = np.array([r["quat_wxyz"] for r in recs])
    s = np.array([r["s"] for r in recs])
    cal = emtrack.calibrate_points(p, q, s, source=str(tmp_path / "pts.jsonl"))
    assert without_created(cal.to_toml()) == without_created((tmp_path / "cli.toml").read_text())
    sol = emtrack.solve(s, gains=cal)
    # Up to the hemisphere (the points lie on both sides of x = 0).
    d = np.minimum(np.linalg.norm(sol.position_m - p, axis=1), np.linalg.norm(sol.position_m + p, axis=1))
    assert d.max() < 2e-3


def test_ilemt_stage_records_round_trip_through_python(cli, tmp_path):
    """Calibrate on the ILEMT 9_15 calibration records in Python, solve its test
    records in Python: the accuracy of the command line's acceptance test, and the same
    records as `emtrack solve --model characterized --output-frame stage` on the coil
    file Python wrote."""
    data = ILEMT / "cal_9_15_premo_cmu"
    model = emtrack.calibrate_stage(data / "calibration.jsonl", start=REPO / "docs" / "stage-9_15-start.toml")
    assert model.has_stage and model.has_correction and model.workspace is not None
    model.save(tmp_path / "coils.toml")
    assert emtrack.load_coils(tmp_path / "coils.toml").to_toml() == model.to_toml()
    test = emtrack.read_stage_records(data / "test.jsonl")
    n = len(test["s"])
    assert n > 1000 and test["position_m"].shape == (n, 3)
    for correction, limit_m in [(False, 0.40e-3), (True, 0.25e-3)]:
        sol = emtrack.solve(test["s"], model=model, output_frame="stage", correction=correction)
        assert not sol.error_mask.any(), [e for e in sol.error if e][:3]
        d = np.linalg.norm(sol.position_m - test["position_m"], axis=1)
        assert np.sqrt((d**2).mean()) <= limit_m, np.sqrt((d**2).mean())
        dot = np.abs((sol.quat_wxyz * test["quat_wxyz"]).sum(1)).clip(max=1)
        orientation_rms_deg = np.degrees(np.sqrt(((2 * np.arccos(dot)) ** 2).mean()))
        assert orientation_rms_deg <= 0.27
        args = ["solve", "--model", "characterized", "--coils", tmp_path / "coils.toml", "--output-frame", "stage"]
        if not correction:
            args.append("--no-correction")
        code, out, err = cli(*args, data / "test.jsonl")
        assert code == 0, err
        records = json_lines(out)
        assert [r.get("error") for r in records] == sol.error
        assert sol.position_m.tolist() == [r["position_m"] for r in records]
        assert sol.quat_wxyz.tolist() == [r["quat_wxyz"] for r in records]
        assert sol.residual.tolist() == [r["residual"] for r in records]


def test_a_bad_coil_file_is_named(tmp_path):
    (tmp_path / "bad.toml").write_text("[[transmitter]]\ngain = 'x'\n")
    with pytest.raises(emtrack.EmtrackError, match="bad.toml"):
        emtrack.load_coils(tmp_path / "bad.toml")
    with pytest.raises(emtrack.EmtrackError):
        emtrack.load_coils(tmp_path / "missing.toml")
    with pytest.raises(emtrack.EmtrackError, match="bad.toml: line 1"):
        emtrack.calibrate_stage(tmp_path / "bad.toml")


FS, F, SLOT, SETTLE = 100_000.0, 10_000.0, 200, 40


def synth_capture(s, phase0=0.7, noise=0.0, seed=0):
    """Receiver samples of frames of matrices `s` (docs/reference.md §4.7): in slot t,
    channel r carries S[r][t]·cos(2πFn/fs + φ0)."""
    n = np.arange(len(s) * 3 * SLOT)
    carrier = np.cos(2 * np.pi * F * n / FS + phase0)
    slot = (n // SLOT) % 3
    frame = n // (3 * SLOT)
    x = s[frame, :, slot] * carrier[:, None]
    rng = np.random.default_rng(seed)
    return x + noise * rng.normal(size=x.shape)


def test_demodulate_equals_track_emit_matrices(cli, tmp_path):
    p = np.array([[0.25, 0.05 * k, 0.1] for k in range(-3, 4)])
    q = np.tile([0.9, 0.1, -0.3, 0.2] / np.linalg.norm([0.9, 0.1, -0.3, 0.2]), (len(p), 1))
    s = emtrack.signal_matrix(p, q)
    x = synth_capture(s, noise=0.5)
    raw = tmp_path / "cap.f32"
    x.astype("<f4").tofile(raw)
    d = emtrack.demodulate(x, FS)
    assert d["s"].shape == (len(s), 3, 3) and not d["error_mask"].any()
    assert np.abs(d["s"] - s).max() < 1e-3 * np.abs(s).max()
    code, out, err = cli("track", "--raw-f32", "--channels", "3", "--sample-rate", "100000", "--emit", "matrices", raw)
    assert code == 0, err
    records = json_lines(out)
    assert [r["s"] for r in records] == d["s"].tolist()
    assert [r["t_s"] for r in records] == d["t_s"].tolist()
    # Poses of the same capture: track equals the streaming tracker pushed in chunks.
    code, out, err = cli("track", "--raw-f32", "--channels", "3", "--sample-rate", "100000", raw)
    assert code == 0, err
    poses = json_lines(out)
    t = emtrack.Tracker(sample_rate=FS)
    got = []
    for chunk in np.array_split(x, [1, 250, 1999, 2000, 3000]):
        got.append(t.push_samples(chunk))
    assert sum(len(g) for g in got) == len(s) == t.frames
    pos = np.concatenate([g.position_m for g in got])
    assert pos.tolist() == [r["position_m"] for r in poses]
    assert np.concatenate([g.t_s for g in got]).tolist() == [r["t_s"] for r in poses]
    assert np.abs(pos - p).max() < 1e-3
    with pytest.raises(ValueError, match="channel"):
        emtrack.demodulate(x, FS, receiver_channels=(0, 1, 5))
    with pytest.raises(ValueError, match="idle"):
        emtrack.demodulate(x, FS, sync="auto")
    with pytest.raises(ValueError, match="samples"):
        emtrack.demodulate(x[:, 0], FS)


def test_streaming_matrices_keep_the_hemisphere_continuity():
    a = np.radians(np.linspace(45, 135, 91))
    p = 0.3 * np.stack([np.cos(a), np.sin(a), np.full_like(a, 0.2)], 1)
    s = emtrack.signal_matrix(p, np.tile([1.0, 0, 0, 0], (len(a), 1)))
    whole = emtrack.solve(s, hemisphere="auto")
    t = emtrack.Tracker(hemisphere="auto")
    parts = [t.push_matrices(c) for c in np.array_split(s, 7)]
    assert np.array_equal(np.concatenate([x.position_m for x in parts]), whole.position_m)
    one = t.push_matrices(s[-1])
    assert one.error is None and one.position_m.shape == (3,)
    with pytest.raises(ValueError, match="no capture"):
        t.push_samples(np.zeros((10, 3)))
