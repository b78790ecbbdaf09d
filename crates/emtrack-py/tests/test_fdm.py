"""Frequency division in Python (issue 15): `demodulate(multiplex="fdm")` and the
streaming `Tracker` on a capture written by `emtrack simulate --capture --multiplex
fdm`, against `emtrack track --multiplex fdm` on the same file; bad carriers raise the
command line's message."""

import numpy as np
import pytest

import emtrack
from conftest import json_lines

FS = 100_000.0
POSES = "\n".join(
    f'{{"position_m": [{0.25 + 0.01 * k}, {0.04 * k - 0.1}, 0.08], "quat_wxyz": [0.5, 0.5, 0.5, 0.5]}}'
    for k in range(6)
)


def fdm_capture(cli, tmp_path, *extra):
    """A raw f32 FDM capture of six poses (hum, an unknown carrier phase, noise)."""
    (tmp_path / "poses.jsonl").write_text(POSES + "\n")
    raw = tmp_path / "fdm.f32"
    code, _, err = cli(
        "simulate", "--poses", tmp_path / "poses.jsonl", "--capture", raw, "--raw-f32",
        "--multiplex", "fdm", "--phase-deg", "33", "--hum", "1%", "--sample-noise", "0.01%",
        *extra,
    )
    assert code == 0, err
    return raw, np.fromfile(raw, dtype="<f4").astype(np.float64).reshape(-1, 3)


@pytest.mark.parametrize("hop", [None, 150])
def test_fdm_demodulate_equals_track_multiplex_fdm(cli, tmp_path, hop):
    raw, x = fdm_capture(cli, tmp_path)
    hop_args = [] if hop is None else ["--hop-samples", str(hop)]
    code, out, err = cli(
        "track", raw, "--raw-f32", "--channels", "3", "--multiplex", "fdm", "--emit", "matrices",
        *hop_args,
    )
    assert code == 0, err
    records = json_lines(out)
    d = emtrack.demodulate(x, FS, multiplex="fdm", hop_samples=hop)
    assert len(records) == len(d["s"]) == (6 if hop is None else 21)
    assert not d["error_mask"].any()
    assert np.abs(d["s"] - np.array([r["s"] for r in records])).max() <= 1e-12 * np.abs(d["s"]).max()
    assert d["frame"].tolist() == [r["frame"] for r in records]
    # Window centres: (k·hop + (W − 1)/2)/fs, as track stamps them.
    assert d["t_s"].tolist() == [r["t_s"] for r in records]
    step = 600 if hop is None else hop
    assert np.allclose(d["t_s"], (np.arange(len(records)) * step + 299.5) / FS, rtol=0, atol=1e-12)
    assert np.allclose(d["carrier_phase_deg"], [r["carrier_phase_deg"] for r in records], rtol=0, atol=1e-9)
    tdm = emtrack.demodulate(x[:1800], FS)
    assert np.isnan(tdm["carrier_phase_deg"]).all()


def test_fdm_streaming_tracker_equals_track(cli, tmp_path):
    raw, x = fdm_capture(cli, tmp_path)
    code, out, err = cli("track", raw, "--raw-f32", "--channels", "3", "--multiplex", "fdm", "--hop-samples", "250")
    assert code == 0, err
    poses = json_lines(out)
    t = emtrack.Tracker(sample_rate=FS, multiplex="fdm", hop_samples=250)
    got = [t.push_samples(c) for c in np.array_split(x, [1, 250, 999, 1000, 2203])]
    assert sum(len(g) for g in got) == len(poses) == t.frames
    pos = np.concatenate([g.position_m for g in got])
    assert np.abs(pos - np.array([r["position_m"] for r in poses])).max() <= 1e-12
    assert np.concatenate([g.t_s for g in got]).tolist() == [r["t_s"] for r in poses]
    assert np.concatenate([g.frame for g in got]).tolist() == [r["frame"] for r in poses]


def test_bad_fdm_options_raise_the_cli_messages(cli, tmp_path):
    raw, x = fdm_capture(cli, tmp_path)
    code, _, err = cli("track", raw, "--raw-f32", "--channels", "3", "--multiplex", "fdm", "--carriers-hz", "9000,10000,11050")
    assert code == 2
    with pytest.raises(ValueError) as e:
        emtrack.demodulate(x, FS, multiplex="fdm", carriers_hz=(9000, 10000, 11050))
    assert str(e.value) in err and "11050" in str(e.value)
    for py, args in [
        (dict(multiplex="fdm", carriers_hz=(9000, 10000)), ["--multiplex", "fdm", "--carriers-hz", "9000,10000"]),
        (dict(carriers_hz=(9000, 10000, 11000)), ["--carriers-hz", "9000,10000,11000"]),
        (dict(hop_samples=100), ["--hop-samples", "100"]),
        (dict(multiplex="fdm", hop_samples=0), ["--multiplex", "fdm", "--hop-samples", "0"]),
        (dict(multiplex="fdm", idle_slot=True), ["--multiplex", "fdm", "--idle-slot"]),
    ]:
        code, _, err = cli("track", raw, "--raw-f32", "--channels", "3", *args)
        assert code == 2, args
        with pytest.raises(ValueError) as e:
            emtrack.demodulate(x, FS, **py)
        assert str(e.value) in err, (py, str(e.value), err)
    with pytest.raises(ValueError, match="multiplex"):
        emtrack.demodulate(x, FS, multiplex="cdm")
    with pytest.raises(ValueError, match="11050"):
        emtrack.Tracker(sample_rate=FS, multiplex="fdm", carriers_hz=(9000, 10000, 11050))


def test_fractional_or_negative_fdm_sample_counts_are_refused(cli, tmp_path):
    """Regression: `window_samples=600.7` was truncated to 600 by `int()` (a silent
    other window), a negative or huge count raised OverflowError, not ValueError."""
    _, x = fdm_capture(cli, tmp_path)
    for kw in [dict(window_samples=600.7), dict(hop_samples=150.5), dict(hop_samples=True),
               dict(window_samples=-600), dict(hop_samples=-1), dict(hop_samples=2**70)]:
        key = next(iter(kw))
        with pytest.raises(ValueError, match=key):
            emtrack.demodulate(x, FS, multiplex="fdm", **kw)
        with pytest.raises(ValueError, match=key):
            emtrack.Tracker(sample_rate=FS, multiplex="fdm", **kw)
    # Whole numbers of any integer or float type are the same count.
    a = emtrack.demodulate(x, FS, multiplex="fdm", hop_samples=np.int64(150))
    b = emtrack.demodulate(x, FS, multiplex="fdm", hop_samples=150.0)
    assert np.array_equal(a["s"], b["s"]) and len(a["s"]) == 21


@pytest.mark.parametrize("hop", [150, 250, 1300])
def test_fdm_pushes_print_no_end_of_capture_notes(cli, tmp_path, capfd, hop):
    """Regression: every push of overlapping (or gapped) FDM windows printed "trailing
    partial window … is not a pose" (or "… within the frame offset of 0") on stderr,
    the samples after a push's last window being the next push's; the poses are
    those of one push of everything."""
    _, x = fdm_capture(cli, tmp_path)
    capfd.readouterr()
    whole = emtrack.Tracker(sample_rate=FS, multiplex="fdm", hop_samples=hop).push_samples(x)
    t = emtrack.Tracker(sample_rate=FS, multiplex="fdm", hop_samples=hop)
    got = [t.push_samples(c) for c in np.array_split(x, range(97, len(x), 97))]
    assert capfd.readouterr().err == ""
    assert np.concatenate([g.frame for g in got]).tolist() == whole.frame.tolist()
    assert np.abs(np.concatenate([g.position_m for g in got]) - whole.position_m).max() <= 1e-12


def test_nested_or_mode_foreign_sequence_options_are_value_errors(cli, tmp_path):
    """Regression (robustness leftovers, defect 3): `carriers_hz=[[9000, 10000, 11000]]`
    was flattened by `ravel()` and accepted; nested `receiver_channels` were flattened
    and fractional ones truncated; `carrier_hz`/`settle_samples` with `"fdm"` were
    ignored. Each is a ValueError (the command line's message where it has one)."""
    _, x = fdm_capture(cli, tmp_path)
    for bad in ([[9000, 10000, 11000]], np.array([[9000.0], [10000.0], [11000.0]]), 9000.0):
        with pytest.raises(ValueError, match="carriers_hz"):
            emtrack.demodulate(x, FS, multiplex="fdm", carriers_hz=bad)
        with pytest.raises(ValueError, match="carriers_hz"):
            emtrack.Tracker(sample_rate=FS, multiplex="fdm", carriers_hz=bad)
    for bad in (np.array([[0], [1], [2]]), (0.5, 1, 2), (True, 1, 2)):
        with pytest.raises(ValueError, match="receiver_channels"):
            emtrack.demodulate(x, FS, multiplex="fdm", receiver_channels=bad)
    for kw, args in [
        (dict(carrier_hz=9000.0), ["--carrier-hz", "9000"]),
        (dict(settle_samples=10), ["--settle-samples", "10"]),
    ]:
        code, _, err = cli("track", tmp_path / "fdm.f32", "--raw-f32", "--multiplex", "fdm", *args)
        assert code == 2, args
        with pytest.raises(ValueError) as e:
            emtrack.demodulate(x, FS, multiplex="fdm", **kw)
        assert str(e.value) in err, (kw, str(e.value), err)
        with pytest.raises(ValueError):
            emtrack.Tracker(sample_rate=FS, multiplex="fdm", **kw)
    with pytest.raises(ValueError, match="slot_samples"):
        emtrack.demodulate(x, FS, slot_samples=200.5)
    # Flat sequences, numpy arrays included, still work.
    a = emtrack.demodulate(x, FS, multiplex="fdm", carriers_hz=np.array([9000.0, 10000.0, 11000.0]))
    b = emtrack.demodulate(x, FS, multiplex="fdm", receiver_channels=np.arange(3))
    assert np.array_equal(a["s"], b["s"])


def test_non_finite_samples_are_error_records(cli, tmp_path):
    """Regression: NaN or infinite samples gave `demodulate` records of NaN with
    `error_mask` False and no message; now each such window is an error record."""
    _, x = fdm_capture(cli, tmp_path)
    for bad in (np.nan, np.inf):
        y = x.copy()
        y[100, 0] = bad
        d = emtrack.demodulate(y, FS, multiplex="fdm")
        assert d["error_mask"][0] and "not finite" in d["error"][0]
        assert not d["error_mask"][1:].any() and np.isfinite(d["s"][1:]).all()
