"""Several sensors of a tracker configuration (docs/reference.md §4.12): the records of
``emtrack track --tracker-config`` as arrays, one :class:`SensorSolution` per sensor."""

from __future__ import annotations

import os
from typing import Any, Dict, List, Optional, Sequence, Union

import numpy as np

from . import _emtrack
from . import Solution, _batch, _float_array, _multiplex_options, _sample_count, _tdm_only, DEFAULT_DISTORTION_THRESHOLD

PathLike = Union[str, "os.PathLike[str]"]

#: The statuses of a classified sensor (docs/reference.md §4.2, §5).
STATUSES = ("OK", "MISSING", "OUT_OF_VOLUME", "DISTORTED")


class SensorSolution(Solution):
    """One sensor's records of a push, one row per frame: the fields of
    :class:`Solution` and those ``track --tracker-config`` adds.

    ``status[i]`` is ``"OK"``, ``"MISSING"`` (no pose: ``error[i]`` says why, e.g. ``no
    signal on receiver channel 3``), ``"OUT_OF_VOLUME"`` or ``"DISTORTED"`` (the pose is
    kept, not to be trusted). The tool keys are NaN where the command line's record
    has no such key: ``tip_position_m`` for a sensor without ``tip_from_sensor_m``,
    ``to_reference_*`` for the reference itself or when the reference has no pose in
    that frame, and every one on an error record.
    """

    __slots__ = ()

    FIELDS = Solution.FIELDS + (
        "sensor",
        "status",
        "tip_position_m",
        "to_reference_position_m",
        "to_reference_quat_wxyz",
        "tip_to_reference_position_m",
        "clipped",
        "quadrature",
    )

    #: The sensor's name (the configuration's ``name``).
    sensor = property(lambda self: self._d["sensor"])
    #: F statuses: ``OK``, ``MISSING``, ``OUT_OF_VOLUME`` or ``DISTORTED``.
    status = property(lambda self: self._get("status"))
    #: (F, 3) a tool's tip in the tracker (or lab) frame, ``p + R·tip_from_sensor_m``.
    tip_position_m = property(lambda self: self._get("tip_position_m"))
    #: (F, 3) the sensor's position in the reference sensor's frame (``<Name>To<Reference>``).
    to_reference_position_m = property(lambda self: self._get("to_reference_position_m"))
    #: (F, 4) its attitude in the reference frame, ``[w, x, y, z]``, ``w ≥ 0``.
    to_reference_quat_wxyz = property(lambda self: self._get("to_reference_quat_wxyz"))
    #: (F, 3) the tip in the reference frame (``<Name>TipTo<Reference>``).
    tip_to_reference_position_m = property(lambda self: self._get("tip_to_reference_position_m"))
    #: (F,) saturated samples of the frame on the sensor's channels (samples only, else 0).
    clipped = property(lambda self: self._get("clipped"))
    #: (F,) ``‖S_q‖/‖S‖`` after the phase correction (samples only, else NaN).
    quadrature = property(lambda self: self._get("quadrature"))

    def __repr__(self) -> str:
        n = len(self._d["error_mask"])
        counts = {s: 0 for s in STATUSES}
        for s in self._d["status"]:
            counts[s] = counts.get(s, 0) + 1
        shown = ", ".join(f"{k} {v}" for k, v in counts.items() if v)
        return f"SensorSolution({self.sensor!r}: {n} frames; {shown or 'none'})"


class SensorTracker:
    """The sensors of a tracker configuration file (``track --tracker-config FILE``,
    docs/reference.md §4.12, ``docs/tracker-tools.toml``): each sensor on its capture
    channels with its own calibration, coils, hemisphere and workspace, classified
    (``status``), the tools' tips and the poses relative to the reference sensor.

    Push raw samples (pass ``sample_rate`` and the framing, fixed framing, or
    ``multiplex="fdm"`` with ``carriers_hz``, ``window_samples``, ``hop_samples`` as
    :func:`emtrack.demodulate` takes them: a record per window) or each
    frame's per-sensor signal matrices; every push returns ``{name: SensorSolution}``
    in the configuration's order, one row per frame completed. Records equal those of
    ``emtrack track CAPTURE --tracker-config FILE`` with the same options (``gains``
    and ``hemisphere`` for the sensors that give none; ``method``, ``noise_sigma``,
    ``distortion_threshold`` for all; ``output_frame="lab"`` with the configuration's
    ``[lab_from_tracker]`` or ``registration=``). The stream's state (hemisphere
    continuity, warm starts, the partial frame, the frame count) is kept between
    pushes.

    A configuration that cannot be read, or a file it names, raises
    :class:`EmtrackError` with the command line's message (``tracker_config FILE: …``);
    a bad option raises ``ValueError``.
    """

    def __init__(
        self,
        tracker_config: PathLike,
        gains: str = "paper",
        method: str = "refined",
        hemisphere: str = "+x",
        *,
        noise_sigma: Union[str, float] = "0.1%",
        distortion_threshold: float = DEFAULT_DISTORTION_THRESHOLD,
        output_frame: str = "transmitter",
        registration: Optional[PathLike] = None,
        sample_rate: Optional[float] = None,
        carrier_hz: Optional[float] = None,
        slot_samples: int = 200,
        settle_samples: Optional[int] = None,
        frame_offset: int = 0,
        full_scale: float = 250_000.0,
        idle_slot: bool = False,
        reference_channel: Optional[int] = None,
        reference_amplitude: float = 1.0,
        detector: str = "least-squares",
        multiplex: str = "tdm",
        carriers_hz: Optional[Sequence[float]] = None,
        window_samples: Optional[int] = None,
        hop_samples: Optional[int] = None,
    ) -> None:
        if not isinstance(tracker_config, (str, os.PathLike)):
            raise TypeError(
                f"tracker_config: expected a tracker configuration path, got {type(tracker_config).__name__}"
            )
        if not isinstance(gains, (str, os.PathLike)):
            raise TypeError(
                f"gains: expected a named set or a calibration file path, got {type(gains).__name__}"
            )
        if isinstance(noise_sigma, (int, float)) and not isinstance(noise_sigma, bool):
            noise_sigma = repr(float(noise_sigma))
        capture = None
        if sample_rate is not None:
            capture = dict(
                sample_rate=float(sample_rate),
                carrier_hz=_tdm_only(multiplex, carrier_hz, "carrier_hz", 10_000.0),
                slot_samples=_sample_count(slot_samples, "slot_samples"),
                settle_samples=_sample_count(_tdm_only(multiplex, settle_samples, "settle_samples", 40), "settle_samples"),
                frame_offset=_sample_count(frame_offset, "frame_offset"),
                full_scale=float(full_scale),
                idle_slot=bool(idle_slot),
                receiver_channels=(0, 1, 2),
                reference_channel=None if reference_channel is None else int(reference_channel),
                reference_amplitude=float(reference_amplitude),
                detector=detector,
                phase=None,
                **_multiplex_options(multiplex, carriers_hz, window_samples, hop_samples),
            )
        self._t = _emtrack._SensorTracker(
            os.fspath(tracker_config),
            os.fspath(gains),
            method,
            hemisphere,
            str(noise_sigma),
            float(distortion_threshold),
            output_frame,
            None if registration is None else os.fspath(registration),
            capture,
        )

    @property
    def sensors(self) -> List[str]:
        """The sensors' names, in the configuration's order."""
        return self._t.sensors

    @property
    def channels(self) -> List[int]:
        """Every sensor's receiver channels (x, y, z of each), in order."""
        return self._t.channels

    @property
    def frames(self) -> int:
        """Frames tracked so far by :meth:`push_samples`."""
        return self._t.frames

    def _of(self, parts: List[Dict[str, Any]]) -> Dict[str, SensorSolution]:
        return {d["sensor"]: SensorSolution(d) for d in parts}

    def push_matrices(self, s: Any) -> Dict[str, SensorSolution]:
        """Tracks the next frames of signal matrices, ``s`` of shape (F, K, 3, 3) (or
        (K, 3, 3) for one frame), ``s[f][k]`` sensor ``k``'s matrix in the
        configuration's order (as ``track --tracker-config --emit matrices`` writes
        them). Without the capture, a silent receiver is judged against the default
        noise level rather than the one measured in the frame."""
        k = len(self.sensors)
        a, single = _batch(s, (k, 3, 3), "s")
        out = self._of(self._t.push_matrices(a))
        if single:
            return {n: SensorSolution(v._d, True) for n, v in out.items()}
        return out

    def push_samples(self, samples: Any) -> Dict[str, SensorSolution]:
        """Tracks the next raw samples (n_samples, channels): per sensor, the frames
        they complete (with ``frame`` and ``t_s``); the rest waits for the next push."""
        a = _float_array(samples, "samples")
        if a.ndim != 2:
            raise ValueError(f"samples: expected an array of shape (n_samples, channels), got {a.shape}")
        return self._of(self._t.push_samples(a))

    def reset(self) -> None:
        """Forgets the stream: every sensor starts again as configured."""
        self._t.reset()

    def __repr__(self) -> str:
        return f"SensorTracker({', '.join(self.sensors)})"
