"""Calibrations on arrays and files, as the command line's ``emtrack calibrate …``:
three points, known poses, a motion stage, the channel phases, a tool's tip (pivot)
and a paired-point registration. Each returns what the command line writes (the TOML
text) with the object ``solve`` and the trackers take."""

from __future__ import annotations

import os
from typing import Any, Dict, Optional, Sequence, Union

from . import _emtrack
from . import Calibration, CoilModel, Gains, PathLike, _batch, _channels, _float_array, _gains, _sample_count


def calibrate_three_point(
    s: Any,
    a_m: float,
    b_m: float,
    *,
    offset_z_sign: str = "auto",
    allow_zero_dx: bool = False,
    source: str = "<python>",
) -> Calibration:
    """The paper's three-point calibration (eq. 18–20): ``emtrack calibrate
    three-point``. ``s`` is (3, 3, 3): the matrices at P0, P1, P2; ``a_m``, ``b_m`` the
    set-up's distances. Returns the :class:`Calibration` (``to_toml()`` is the file the
    command line writes; ``solve(..., gains=cal)`` uses it)."""
    a = _float_array(s, "s")
    return _emtrack.calibrate_three_point(
        a, float(a_m), float(b_m), offset_z_sign, bool(allow_zero_dx), source
    )


def calibrate_points(
    position_m: Any,
    quat_wxyz: Any,
    s: Any,
    *,
    rank_one: bool = False,
    fit_offset: bool = False,
    weights: str = "relative",
    keep_outliers: bool = False,
    source: str = "<python>",
) -> Calibration:
    """Least-squares gains from known poses: ``emtrack calibrate points`` (outliers
    screened and the fit repeated unless ``keep_outliers``)."""
    p, _ = _batch(position_m, (3,), "position_m")
    q, _ = _batch(quat_wxyz, (4,), "quat_wxyz")
    m, _ = _batch(s, (3, 3), "s")
    return _emtrack.calibrate_points(
        p, q, m, bool(rank_one), bool(fit_offset), weights, bool(keep_outliers), source
    )


def calibrate_stage(
    records: Union[PathLike, Sequence[PathLike]],
    coils: Optional[PathLike] = None,
    *,
    signal: str = "s",
    force: bool = False,
    max_residual: float = 0.01,
    keep_outliers: bool = False,
    weights: str = "relative",
    correction: bool = True,
    workspace_margin_m: float = 0.02,
    start: Optional[PathLike] = None,
) -> CoilModel:
    """The coils and both frames from motion-stage records: ``emtrack calibrate stage
    RECORDS… [--coils START] [--signal s|s_lr]`` (docs/reference.md §4.11).

    Args:
        records: one or more files of stage records, fitted together.
        coils: the nominal start (``--coils START.toml``: a ``[stage]`` table, optionally
            coil tables); None searches the transmitter's place. ``start=`` is the
            same (the older name).
        signal: ``"s"`` or ``"s_lr"``, the records' signal used.
        force, max_residual, keep_outliers, weights, correction, workspace_margin_m:
            ``--force``, ``--max-residual``, ``--keep-outliers``, ``--weights``,
            ``--no-correction`` (False), ``--workspace-margin-m``.

    Returns:
        The :class:`CoilModel`: ``to_toml()`` is the coil file the command line writes
        (the same text but ``created``), ``solve(..., model=m, output_frame="stage")``
        tracks with it, and ``m.report`` holds the figures the command line prints:
        ``records_used``, ``records``, ``duplicates``, ``unknowns``, ``start``,
        ``iterations``, ``residual_rms`` and ``sigma`` (fractions of each record's
        largest signal), ``excluded`` and ``worst`` (records with ``source``,
        ``line``, ``file``, ``residual``, ``quadrature_ratio``), ``per_file``,
        ``quadrature_correlation``, ``stage_from_transmitter`` and
        ``mover_from_sensor`` (``position_m``, ``rotation_deg`` about ``axis``, their
        standard errors), ``gains`` and ``gains_std``, ``coils`` (centre and axis of
        each, with standard errors), ``rcond``, ``worst_determined``,
        ``variance_inflation``, ``correction`` (its cross-validation and orders),
        ``problems`` (with ``force``) and ``log`` (the fit's progress lines).

    A poor fit or an undetermined parameter raises :class:`EmtrackError` unless
    ``force``. The GIL is released during the fit."""
    if start is not None:
        if coils is not None:
            raise ValueError("calibrate_stage: give coils= or start=, not both")
        coils = start
    if isinstance(records, (str, os.PathLike)):
        records = [records]
    if not isinstance(records, (list, tuple)) or not all(isinstance(r, (str, os.PathLike)) for r in records):
        raise TypeError(f"records: expected a stage-record file path or a list of them, got {type(records).__name__}")
    if coils is not None and not isinstance(coils, (str, os.PathLike)):
        raise TypeError(f"coils: expected a start file path, got {type(coils).__name__}")
    paths = [os.fspath(r) for r in records]
    return _emtrack.calibrate_stage(
        paths,
        None if coils is None else os.fspath(coils),
        signal,
        bool(force),
        float(max_residual),
        bool(keep_outliers),
        weights,
        bool(correction),
        float(workspace_margin_m),
    )


def calibrate_phase(
    samples: Any,
    sample_rate: float,
    *,
    carrier_hz: float = 10_000.0,
    slot_samples: int = 200,
    settle_samples: int = 40,
    frame_offset: int = 0,
    full_scale: float = 250_000.0,
    idle_slot: bool = False,
    sync: str = "none",
    receiver_channels: Sequence[int] = (0, 1, 2),
    reference_channel: Optional[int] = None,
    reference_amplitude: float = 1.0,
    detector: str = "least-squares",
    gains: Gains = "paper",
    source: str = "<python>",
) -> Dict[str, Any]:
    """Receiver and transmitter phase offsets from a capture at a fixed pose:
    ``emtrack calibrate phase CAPTURE [capture flags] [--gains G] --output CAL.toml``.

    The frames are demodulated as :func:`demodulate` does (the same framing and
    capture options); frames with an error or clipped samples are not used.

    Args:
        samples: (n_samples, channels) receiver samples (read as f32, as a capture).
        sample_rate: Hz.
        gains: the gains the phases are written beside: a calibration file path or a
            :class:`Calibration` (its keys kept), a named set, a (3, 3) array.
        source: the capture's name in the file (``phase_source``) and in messages.

    Returns:
        ``receiver_phase_deg`` (3,), ``transmitter_phase_deg`` (3,), ``frames`` (used),
        ``total_frames``, ``quadrature_rms`` (left after the correction, relative),
        ``toml`` (the file the command line writes; only ``phase_created`` differs) and
        ``calibration`` (a :class:`Calibration` of it: ``Tracker(phase=cal)``,
        ``demodulate(..., phase=cal)``). Fewer than 3 usable frames raise
        :class:`EmtrackError`."""
    a = _float_array(samples, "samples")
    if a.ndim != 2:
        raise ValueError(f"samples: expected an array of shape (n_samples, channels), got {a.shape}")
    return _emtrack.calibrate_phase(
        a,
        float(sample_rate),
        float(carrier_hz),
        _sample_count(slot_samples, "slot_samples"),
        _sample_count(settle_samples, "settle_samples"),
        _sample_count(frame_offset, "frame_offset"),
        float(full_scale),
        bool(idle_slot),
        sync,
        _channels(receiver_channels, "receiver_channels"),
        None if reference_channel is None else int(reference_channel),
        float(reference_amplitude),
        detector,
        _gains(gains),
        str(source),
    )


def calibrate_pivot(
    position_m: Any,
    quat_wxyz: Any,
    *,
    min_swing_deg: float = 5.0,
    source: str = "<python>",
) -> Dict[str, Any]:
    """A tool's tip offset from poses of its sensor pivoting about a fixed point:
    ``emtrack calibrate pivot`` (least squares ``R_i t + p_i = c``).

    Args:
        position_m, quat_wxyz: (N, 3), (N, 4) poses (e.g. a :class:`Solution`'s);
            rows with NaN (error records) are skipped and counted, as the command line
            skips ``"error"`` records.
        min_swing_deg: smallest rms swing that determines the tip (``--min-swing-deg``).
        source: the input's name in messages and in the file.

    Returns:
        ``tip_from_sensor_m`` (3,), ``pivot_m`` (3,), ``rms_m``, ``max_m``,
        ``max_index`` (input row), ``poses``, ``skipped``, ``max_tilt_deg``,
        ``swing_deg`` (3,), ``weakest_direction`` (3,) and ``toml``: the file
        ``--output`` writes. A recording that does not determine the tip raises
        :class:`EmtrackError` with the command line's message.
    """
    p, _ = _batch(position_m, (3,), "position_m")
    q, _ = _batch(quat_wxyz, (4,), "quat_wxyz")
    return _emtrack.calibrate_pivot(p, q, float(min_swing_deg), source)


def register(tracker_m: Any, lab_m: Any, *, source: str = "<python>") -> Dict[str, Any]:
    """Paired-point rigid registration of tracker points to lab points (Umeyama):
    ``emtrack calibrate register``.

    Args:
        tracker_m, lab_m: (N, 3) the same points in the tracker and the lab frame, in
            the same order, metres.

    Returns:
        ``lab_from_tracker`` as ``position_m`` (3,), ``quat_wxyz`` (4,) and ``matrix``
        (4, 4, metres); ``fre_m`` (N,) the fiducial registration errors, ``fre_rms_m``,
        ``fre_max_m``, ``max_index``, ``points``, and ``toml``: the registration file
        the command line writes (``--registration`` reads it).
    """
    a, _ = _batch(tracker_m, (3,), "tracker_m")
    b, _ = _batch(lab_m, (3,), "lab_m")
    return _emtrack.register(a, b, source)
