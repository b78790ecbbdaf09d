"""emtrack: six-degree-of-freedom electromagnetic tracking on numpy arrays.

The Python face of emtrack (https: the repository's docs/reference.md §7): the same
solver, models, signal chain, calibrations and files as the ``emtrack`` command line,
on numpy arrays, in-process. Conventions (docs/reference.md §1): ``S[r][t]`` is the
amplitude on receiver axis ``r`` while transmitter axis ``t`` is driven; positions are
metres in the transmitter frame; angles are radians; quaternions are ``[w, x, y, z]``
of the attitude ``Pᵀ`` (sensor frame to transmitter frame), ``w ≥ 0``.

>>> import numpy as np, emtrack
>>> s = emtrack.signal_matrix([0.2, 0.1, 0.15], [1.0, 0.0, 0.0, 0.0], gains="paper")
>>> sol = emtrack.solve(s, gains="paper")
>>> bool(np.allclose(sol.position_m, [0.2, 0.1, 0.15]))
True

Errors: a runtime failure (a file that cannot be read, a fit that fails) raises
:class:`EmtrackError` with the command line's message; a bad value, shape or option
raises ``ValueError``; a wrong type or dtype raises ``TypeError``. A record that cannot
be solved is not an exception: it is flagged in the result's ``error_mask`` with its
message in ``error``, as the command line's ``"error"`` records.
"""

from __future__ import annotations

import operator
import os
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from . import _emtrack
from ._emtrack import Calibration, CoilModel, EmtrackError

__version__: str = _emtrack.__version__

__all__ = [
    "__version__",
    "EmtrackError",
    "Calibration",
    "CoilModel",
    "Solution",
    "Tracker",
    "SensorTracker",
    "SensorSolution",
    "solve",
    "signal_matrix",
    "cramer_rao",
    "demodulate",
    "calibrate_three_point",
    "calibrate_points",
    "calibrate_stage",
    "calibrate_phase",
    "calibrate_pivot",
    "register",
    "read_sequence",
    "write_sequence",
    "load_coils",
    "load_calibration",
    "read_stage_records",
    "DEFAULT_DISTORTION_THRESHOLD",
]

#: The default distortion threshold √(q/3), q the 99.9 % quantile of χ² with 3 degrees
#: of freedom (as ``--distortion-threshold``).
DEFAULT_DISTORTION_THRESHOLD = 2.32853

PathLike = Union[str, "os.PathLike[str]"]
Gains = Union[str, "os.PathLike[str]", Calibration, CoilModel, Any]


def _float_array(x: Any, what: str) -> np.ndarray:
    """``x`` as a C-contiguous float64 array: real numbers only (TypeError otherwise)."""
    try:
        a = np.asarray(x)
    except Exception as e:  # ragged lists and the like
        raise ValueError(f"{what}: not an array of numbers ({e})") from None
    if a.dtype == np.bool_ or not (
        np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)
    ):
        raise TypeError(f"{what}: expected real numbers, got an array of dtype {a.dtype}")
    return np.ascontiguousarray(a, dtype=np.float64)


def _batch(x: Any, dims: Tuple[int, ...], what: str) -> Tuple[np.ndarray, bool]:
    """``(N, *dims)`` float64 data and whether a single record ``dims`` was given."""
    a = _float_array(x, what)
    if a.shape == dims:
        return a.reshape((1,) + dims), True
    if a.ndim != len(dims) + 1 or a.shape[1:] != dims:
        shape = ", ".join(str(d) for d in dims)
        raise ValueError(f"{what}: expected an array of shape (N, {shape}) or ({shape}), got {a.shape}")
    return a, False


def _gains(g: Gains) -> Any:
    if isinstance(g, (Calibration, CoilModel, str)):
        return g
    if isinstance(g, os.PathLike):
        return os.fspath(g)
    a = _float_array(g, "gains")
    if a.shape != (3, 3):
        raise ValueError(f"gains: expected a (3, 3) array, got shape {a.shape}")
    return a


def _model(m: Union[None, CoilModel, PathLike]) -> Optional[CoilModel]:
    if m is None or isinstance(m, CoilModel):
        return m
    if isinstance(m, (str, os.PathLike)):
        return load_coils(m)
    raise TypeError(f"model: expected a CoilModel or a coil file path, got {type(m).__name__}")


class Solution:
    """Poses of ``N`` signal matrices, one row per record, in input order.

    Records that could not be solved have ``error_mask[i] == True``, their message in
    ``error[i]`` (the command line's ``"error"``; also ``errors[i]``) and NaN in every
    numeric field. The solver's outputs (position, attitude, quaternion, residual,
    distortion, uncertainties) are numpy arrays filled by the solve; the angles
    (``r_m``, ``alpha_rad``, ``beta_rad``, ``euler_rad``) and the ``error`` list are
    computed from them on first access (the same f64 as the command line's records),
    so a solve pays only for what it produces. Arrays are read-only views of one solve:
    copy before modifying.
    """

    __slots__ = ("_d", "_single", "_cache")

    #: Fields, in the command line's record order.
    FIELDS = (
        "position_m",
        "quat_wxyz",
        "attitude",
        "r_m",
        "alpha_rad",
        "beta_rad",
        "euler_rad",
        "residual",
        "position_std_m",
        "attitude_std_rad",
        "distortion",
        "distorted",
        "error_mask",
        "error",
        "frame",
        "t_s",
    )

    def __init__(self, d: Dict[str, Any], single: bool = False) -> None:
        self._d = d
        self._single = single
        self._cache: Dict[str, Any] = {}

    def _get(self, name: str) -> Any:
        v = self._cache.get(name)
        if v is None:
            v = self._compute(name)
            if v is None:
                return None
            self._cache[name] = v
        return v[0] if self._single else v

    def _compute(self, name: str) -> Any:
        d = self._d
        if name in ("r_m", "alpha_rad", "beta_rad", "euler_rad"):
            angles = _emtrack.pose_angles(d["position_m"], d["attitude"])
            for k, v in angles.items():
                self._cache[k] = v
            return angles[name]
        if name in ("position_std_m", "attitude_std_rad"):
            v = d[name]
            return np.full((len(d["error_mask"]), 3), np.nan) if v is None else v
        if name == "error":
            out: List[Optional[str]] = [None] * len(d["error_mask"])
            for i, m in zip(d["error_index"].tolist(), d["error_message"]):
                out[i] = m
            return out
        return d.get(name)

    #: (N, 3) sensor position, metres (in the output frame).
    position_m = property(lambda self: self._get("position_m"))
    #: (N, 4) attitude ``Pᵀ`` as ``[w, x, y, z]``, ``w ≥ 0``.
    quat_wxyz = property(lambda self: self._get("quat_wxyz"))
    #: (N, 3, 3) attitude ``Pᵀ`` as a rotation matrix (sensor → transmitter frame).
    attitude = property(lambda self: self._get("attitude"))
    #: (N,) distance ``R``, metres.
    r_m = property(lambda self: self._get("r_m"))
    #: (N,) azimuth ``α ∈ (−π, π]``, radians.
    alpha_rad = property(lambda self: self._get("alpha_rad"))
    #: (N,) elevation ``β ∈ [0, π]``, radians.
    beta_rad = property(lambda self: self._get("beta_rad"))
    #: (N, 3) yaw, pitch, roll ``(ψ, θ, φ)`` of ``P`` (the paper's eq. 17), radians.
    euler_rad = property(lambda self: self._get("euler_rad"))
    #: (N,) relative model misfit ``‖S − Ŝ‖/‖S‖``.
    residual = property(lambda self: self._get("residual"))
    #: (N, 3) one-sigma position uncertainty (refined method; NaN for the closed form).
    position_std_m = property(lambda self: self._get("position_std_m"))
    #: (N, 3) one-sigma attitude uncertainty about the transmitter axes, radians.
    attitude_std_rad = property(lambda self: self._get("attitude_std_rad"))
    #: (N,) distortion indicator ``√(χ²/3)`` (about 1 on clean data).
    distortion = property(lambda self: self._get("distortion"))
    #: (N,) whether ``distortion`` exceeds the threshold.
    distorted = property(lambda self: self._get("distorted"))
    #: (N,) True where the record has an error instead of a pose.
    error_mask = property(lambda self: self._get("error_mask"))
    #: N messages: the error of each record, None where solved.
    error = property(lambda self: self._get("error"))
    #: (N,) capture frame numbers (``Tracker.push_samples`` only, else None).
    frame = property(lambda self: self._get("frame"))
    #: (N,) start of each frame, seconds (``Tracker.push_samples`` only, else None).
    t_s = property(lambda self: self._get("t_s"))

    @property
    def errors(self) -> Dict[int, str]:
        """The failed records only: ``{index: message}`` (index 0 for a (3, 3) input)."""
        return dict(zip(self._d["error_index"].tolist(), self._d["error_message"]))

    @property
    def ok(self) -> np.ndarray:
        """(N,) True where the record was solved."""
        return ~self.error_mask

    @property
    def euler_deg(self) -> np.ndarray:
        """(N, 3) ``(ψ, θ, φ)`` in degrees (the command line's ``psi_deg`` …)."""
        return np.degrees(self.euler_rad)

    def as_dict(self) -> Dict[str, Any]:
        """Every field (computing the lazy ones), as a dict of arrays."""
        return {f: getattr(self, f) for f in self.FIELDS}

    def __len__(self) -> int:
        return 1 if self._single else len(self._d["error_mask"])

    def __repr__(self) -> str:
        n = len(self._d["error_mask"])
        bad = len(self._d["error_message"])
        return f"Solution({n} records, {n - bad} solved, {bad} errors)"

    @classmethod
    def _of(cls, d: Dict[str, Any], single: bool = False) -> "Solution":
        return cls(d, single)


def solve(
    s: Any,
    gains: Gains = "paper",
    method: str = "refined",
    hemisphere: str = "+x",
    model: Union[None, CoilModel, PathLike] = None,
    *,
    noise_sigma: Union[str, float] = "0.1%",
    distortion_threshold: float = DEFAULT_DISTORTION_THRESHOLD,
    output_frame: str = "transmitter",
    correction: bool = True,
    threads: Optional[int] = None,
) -> Solution:
    """Poses from signal matrices, as ``emtrack solve`` computes them.

    Args:
        s: signal matrices, shape (N, 3, 3) (or one (3, 3)), ``s[n][r][t]``.
        gains: a named set (``"paper"``, ``"paper-isotropic"``, ``"paper-experiment"``,
            ``"paper-experiment-isotropic"``), a calibration file path, a
            :class:`Calibration`, a :class:`CoilModel` (its gain matrix only) or a
            (3, 3) array ``G[r][t]``.
        method: ``"refined"`` (closed form + maximum likelihood, with uncertainties) or
            ``"closed-form"`` (the paper's eq. 7–17).
        hemisphere: ``+x -x +y -y +z -z``, ``auto``, ``auto:H`` or ``"x,y,z"``.
        model: a characterized :class:`CoilModel` (or its file): ``--model
            characterized --coils FILE``; with a ``[workspace]`` the workspace search
            is used and ``hemisphere`` is not.
        noise_sigma: assumed noise for the distortion indicator: ``SIGMA`` or ``"P%"``.
        distortion_threshold: ``distorted`` above this.
        output_frame: ``"transmitter"``, ``"stage"`` (``stage_from_mover``, needs a
            model with ``[stage]`` frames) or ``"lab"`` (gains a Calibration with
            ``transmitter_offset_m``).
        correction: apply the model's ``[correction]`` (``--no-correction`` = False).
        threads: threads of the batch (None: every core; 1: the calling thread). The
            ``auto`` hemisphere and a workspace's warm start follow the records in
            order and run on one thread.

    Returns:
        A :class:`Solution` (fields without the leading axis for a (3, 3) input).

    The GIL is released while solving; the batch uses the batched closed form.
    """
    a, single = _batch(s, (3, 3), "s")
    if isinstance(noise_sigma, (int, float)) and not isinstance(noise_sigma, bool):
        noise_sigma = repr(float(noise_sigma))
    if threads is not None and (not isinstance(threads, int) or isinstance(threads, bool)):
        raise TypeError(f"threads: expected an int or None, got {type(threads).__name__}")
    if threads is not None and threads < 1:
        raise ValueError("threads must be at least 1")
    d = _emtrack.solve(
        a,
        _gains(gains),
        method,
        hemisphere,
        _model(model),
        str(noise_sigma),
        float(distortion_threshold),
        output_frame,
        bool(correction),
        threads,
    )
    return Solution._of(d, single)


def _poses(position_m: Any, quat_wxyz: Any) -> Tuple[np.ndarray, np.ndarray, bool]:
    p, single = _batch(position_m, (3,), "position_m")
    q, _ = _batch(quat_wxyz, (4,), "quat_wxyz")
    return p, q, single


def signal_matrix(
    position_m: Any,
    quat_wxyz: Any,
    gains: Gains = "paper",
    model: Union[None, CoilModel, PathLike] = None,
) -> np.ndarray:
    """Signal matrices of poses: ``S = −G ∘ (P·M)/R³`` (the paper, eq. 6) or, with a
    coil ``model``, its exact field.

    Args:
        position_m: (N, 3) or (3,) positions, metres, transmitter frame.
        quat_wxyz: (N, 4) or (4,) attitudes ``Pᵀ`` (unit quaternions within 1e-3).
        gains: as :func:`solve`.
        model: a :class:`CoilModel` instead of the dipole model with ``gains``.

    Returns:
        (N, 3, 3) (or (3, 3)) ``S[r][t]``; NaN where a coil model is undefined.
    """
    p, q, single = _poses(position_m, quat_wxyz)
    s = _emtrack.signal_matrix(p, q, _gains(gains), _model(model))
    return s[0] if single else s


def cramer_rao(
    position_m: Any,
    quat_wxyz: Any,
    sigma: float,
    gains: Gains = "paper",
    model: Union[None, CoilModel, PathLike] = None,
) -> Dict[str, np.ndarray]:
    """The Cramér–Rao bound of poses under iid Gaussian noise ``sigma`` (signal units)
    on each of the nine signals: the covariance no unbiased estimator beats.

    Returns:
        ``position_std_m`` (N, 3), ``attitude_std_rad`` (N, 3), ``position_rms_m``
        (N,), ``attitude_rms_rad`` (N,), ``covariance`` (N, 6, 6) over
        (position, small attitude rotation); NaN where the information is singular.
    """
    p, q, single = _poses(position_m, quat_wxyz)
    d = _emtrack.cramer_rao(p, q, float(sigma), _gains(gains), _model(model))
    return {k: v[0] for k, v in d.items()} if single else d


def demodulate(
    samples: Any,
    sample_rate: float,
    *,
    carrier_hz: Optional[float] = None,
    slot_samples: int = 200,
    settle_samples: Optional[int] = None,
    frame_offset: int = 0,
    full_scale: float = 250_000.0,
    idle_slot: bool = False,
    sync: str = "none",
    receiver_channels: Sequence[int] = (0, 1, 2),
    reference_channel: Optional[int] = None,
    reference_amplitude: float = 1.0,
    detector: str = "least-squares",
    phase: Union[None, Calibration, Tuple[Sequence[float], Sequence[float]]] = None,
    gains: Gains = "paper",
    multiplex: str = "tdm",
    carriers_hz: Optional[Sequence[float]] = None,
    window_samples: Optional[int] = None,
    hop_samples: Optional[int] = None,
) -> Dict[str, Any]:
    """Signal matrices from raw receiver samples: ``emtrack track --emit matrices``
    (``[--multiplex fdm …]``).

    Args:
        samples: (n_samples, channels) receiver samples (signal units; read as f32 as
            a raw capture is).
        sample_rate: Hz.
        carrier_hz, slot_samples, settle_samples, frame_offset, full_scale, idle_slot:
            the framing flags (docs/reference.md §4.7); ``carrier_hz`` [10000] and
            ``settle_samples`` [40] are time division's: given with ``"fdm"``, a
            ValueError (they would be ignored).
        sync: ``"none"`` (fixed framing) or ``"auto"`` (frame lock; needs idle_slot).
        receiver_channels: input channels of receiver x, y, z.
        reference_channel, reference_amplitude: the transmitter-current channel.
        detector: ``"least-squares"`` or ``"plain-lock-in"``.
        phase: a :class:`Calibration` from ``calibrate phase`` or
            ``(receiver_phase_deg, transmitter_phase_deg)``.
        gains: as :func:`solve` (the sign convention of the signed amplitudes).
        multiplex: ``"tdm"`` (one coil per slot) or ``"fdm"``: every coil all the time
            on its own carrier, demodulated per window (docs/reference.md §4.9).
        carriers_hz: with ``"fdm"``, the three carriers of coils x, y, z [9000, 10000,
            11000].
        window_samples: with ``"fdm"``, the window [3 × slot_samples]: whole cycles of
            every carrier (else a ValueError naming the nearest good window).
        hop_samples: with ``"fdm"``, samples from one window's start to the next [the
            window; shorter hops overlap windows, a matrix every hop].
        The messages of bad multiplexing options are ``emtrack track``'s.

    Returns:
        ``frame`` (F,), ``t_s`` (F,: the centre of each frame's or window's
        measurement), ``s`` (F, 3, 3), ``s_quadrature`` (F, 3, 3), ``clipped`` (F,),
        ``phase_deg`` (F,), ``carrier_phase_deg`` (F, 3: each carrier's phase removed
        with ``"fdm"``, NaN with ``"tdm"``), ``lock`` (F values or None),
        ``error_mask`` (F,), ``error`` (F messages or None).
    """
    a = _float_array(samples, "samples")
    if a.ndim != 2:
        raise ValueError(f"samples: expected an array of shape (n_samples, channels), got {a.shape}")
    return _emtrack.demodulate(
        a,
        float(sample_rate),
        _tdm_only(multiplex, carrier_hz, "carrier_hz", 10_000.0),
        _sample_count(slot_samples, "slot_samples"),
        _sample_count(_tdm_only(multiplex, settle_samples, "settle_samples", 40), "settle_samples"),
        _sample_count(frame_offset, "frame_offset"),
        float(full_scale),
        bool(idle_slot),
        sync,
        _channels(receiver_channels, "receiver_channels"),
        None if reference_channel is None else int(reference_channel),
        float(reference_amplitude),
        detector,
        phase,
        _gains(gains),
        multiplex,
        _carriers(carriers_hz),
        _sample_count(window_samples, "window_samples"),
        _sample_count(hop_samples, "hop_samples"),
    )


def _carriers(carriers_hz: Optional[Sequence[float]]) -> Optional[List[float]]:
    """The carriers as floats (their count is checked as ``--carriers-hz`` is): a flat
    sequence; a nested one (``[[9000, 10000, 11000]]``) or a scalar is a ValueError, not
    flattened."""
    if carriers_hz is None:
        return None
    try:
        a = np.asarray(carriers_hz, dtype=float)
    except (TypeError, ValueError) as e:
        raise ValueError(f"carriers_hz: expected three numbers (coil x, y, z) ({e})") from None
    if a.ndim != 1:
        raise ValueError(
            f"carriers_hz: expected a flat sequence of three numbers (coil x, y, z), got shape {a.shape}"
        )
    return [float(f) for f in a]


def _channels(channels: Sequence[int], name: str) -> Tuple[int, ...]:
    """Channel numbers as ints: a flat sequence of whole numbers; a nested sequence
    (``[[0], [1], [2]]``) or a fraction (``0.5``) is a ValueError, never flattened or
    truncated."""
    a = np.asarray(channels)
    if a.ndim != 1:
        raise ValueError(f"{name}: expected a flat sequence of channel numbers, got shape {a.shape}")
    out = []
    for c in channels:
        try:
            if isinstance(c, (bool, np.bool_)):
                raise TypeError
            out.append(operator.index(c))
        except TypeError:
            raise ValueError(f"{name}: {c!r} is not a channel number (a whole number)") from None
    return tuple(out)


def _tdm_only(multiplex: str, value: Any, name: str, default: Any) -> Any:
    """A time-division framing option (``carrier_hz``, ``settle_samples``: ``None`` is
    its default): given with ``multiplex="fdm"``, which would ignore it, it is a
    ValueError with the command line's message."""
    if value is None:
        return default
    if multiplex == "fdm":
        flag = "--" + name.replace("_", "-")
        why = "the carriers are --carriers-hz" if name == "carrier_hz" else "frequency division has no slots to settle"
        raise ValueError(f"{flag} applies with --multiplex tdm, not with --multiplex fdm ({why}): it would be ignored")
    return float(value) if name == "carrier_hz" else value


def _sample_count(value: Optional[int], name: str) -> Optional[int]:
    """A count of samples (``None``: not given) as an int: a fraction (``600.7``), a
    bool or a negative count is a ValueError naming ``name``, never truncated."""
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} {value!r}: expected a whole number of samples")
    try:
        n = operator.index(value)
    except TypeError:
        f = float(value)
        if not f.is_integer():
            raise ValueError(f"{name} {value!r}: expected a whole number of samples") from None
        n = int(f)
    if not 0 <= n < 2**64:
        raise ValueError(f"{name} {n}: expected a whole number of samples, 0 to 2**64 - 1")
    return n


def _multiplex_options(
    multiplex: str,
    carriers_hz: Optional[Sequence[float]],
    window_samples: Optional[int],
    hop_samples: Optional[int],
) -> Dict[str, Any]:
    """The multiplexing keys of a streaming tracker's capture settings."""
    return dict(
        multiplex=multiplex,
        carriers_hz=_carriers(carriers_hz),
        window_samples=_sample_count(window_samples, "window_samples"),
        hop_samples=_sample_count(hop_samples, "hop_samples"),
    )


def read_sequence(path: PathLike) -> Dict[str, Any]:
    """Reads a tracking sequence file (``.igs.mha``, ``.seq.nrrd``: PLUS's, 3D
    Slicer's or ``emtrack serve --record``'s; docs/reference.md §4.9) as arrays, the
    poses ``emtrack convert`` prints.

    Returns:
        ``timestamp_s`` (F,), ``frame_number`` (F,) int64 (−1 where absent) and
        ``transforms``: ``{name: {"position_m" (F, 3), "quat_wxyz" (F, 4) of
        ``tracker_from_sensor``, "matrix" (F, 4, 4) as in the file (millimetres),
        "ok" (F,), "status" [F], "error" [F]}}`` — a frame without the transform or
        with a non-rigid matrix has NaN and ``ok`` False.
    """
    return _emtrack.read_sequence(os.fspath(path))


def write_sequence(
    path: PathLike,
    timestamp_s: Any,
    transforms: Dict[str, Any],
) -> int:
    """Writes poses as a sequence file PLUS and 3D Slicer read (MetaIO for ``….mha``,
    NRRD for ``….nrrd``), as ``emtrack serve --record`` does.

    Args:
        timestamp_s: (F,) frame times, seconds.
        transforms: ``{name: (position_m (F, 3), quat_wxyz (F, 4)[, ok (F,)])}`` or
            ``{name: Solution}``; ``name`` as PLUS names it (``StylusToTracker``).
            A frame whose ``ok`` is False or whose pose has NaN is written INVALID.

    Returns:
        The number of frames written.
    """
    t = _float_array(timestamp_s, "timestamp_s")
    if t.ndim != 1:
        raise ValueError(f"timestamp_s: expected an array of shape (F,), got {t.shape}")
    items = []
    for name, value in transforms.items():
        if isinstance(value, Solution):
            p, q, ok = value.position_m, value.quat_wxyz, value.ok
        else:
            if len(value) not in (2, 3):
                raise ValueError(f"{name}: expected (position_m, quat_wxyz[, ok])")
            p, q = value[0], value[1]
            ok = value[2] if len(value) == 3 else np.ones(len(t), bool)
        pa, _ = _batch(p, (3,), f"{name}: position_m")
        qa, _ = _batch(q, (4,), f"{name}: quat_wxyz")
        ok_a = np.asarray(ok)
        if ok_a.ndim != 1:
            raise ValueError(f"{name}: ok: expected an array of shape (F,), got {ok_a.shape}")
        items.append((str(name), pa, qa, [bool(v) for v in ok_a]))
    return _emtrack.write_sequence(os.fspath(path), t, items)


def load_coils(path: PathLike) -> CoilModel:
    """Loads a coil file (docs/reference.md §4.4, §4.11)."""
    return _emtrack.load_coils(os.fspath(path))


def load_calibration(path: PathLike) -> Calibration:
    """Loads a calibration file (docs/reference.md §4.3)."""
    return _emtrack.load_calibration(os.fspath(path))


def read_stage_records(path: PathLike, signal: str = "s") -> Dict[str, np.ndarray]:
    """Stage records (docs/reference.md §4.11): ``position_m`` (N, 3) and
    ``quat_wxyz`` (N, 4) of ``stage_from_mover``, ``s`` (N, 3, 3), ``line`` (N,)."""
    return _emtrack.read_stage_records(os.fspath(path), signal)


class Tracker:
    """A live tracker: push signal matrices or raw samples, get poses.

    The stream's state is kept between pushes: the ``auto`` hemisphere's continuity, a
    workspace's warm start, and (for samples) the partial frame and the frame count.
    Takes the options of :func:`solve`; pass ``sample_rate`` (and the framing options
    of :func:`demodulate`, fixed framing, or ``multiplex="fdm"`` with its carriers,
    window and hop) to push samples.
    """

    def __init__(
        self,
        gains: Gains = "paper",
        method: str = "refined",
        hemisphere: str = "+x",
        model: Union[None, CoilModel, PathLike] = None,
        *,
        noise_sigma: Union[str, float] = "0.1%",
        distortion_threshold: float = DEFAULT_DISTORTION_THRESHOLD,
        output_frame: str = "transmitter",
        correction: bool = True,
        sample_rate: Optional[float] = None,
        carrier_hz: Optional[float] = None,
        slot_samples: int = 200,
        settle_samples: Optional[int] = None,
        frame_offset: int = 0,
        full_scale: float = 250_000.0,
        idle_slot: bool = False,
        receiver_channels: Sequence[int] = (0, 1, 2),
        reference_channel: Optional[int] = None,
        reference_amplitude: float = 1.0,
        detector: str = "least-squares",
        phase: Union[None, Calibration, Tuple[Sequence[float], Sequence[float]]] = None,
        multiplex: str = "tdm",
        carriers_hz: Optional[Sequence[float]] = None,
        window_samples: Optional[int] = None,
        hop_samples: Optional[int] = None,
    ) -> None:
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
                receiver_channels=_channels(receiver_channels, "receiver_channels"),
                reference_channel=None if reference_channel is None else int(reference_channel),
                reference_amplitude=float(reference_amplitude),
                detector=detector,
                phase=phase,
                **_multiplex_options(multiplex, carriers_hz, window_samples, hop_samples),
            )
        self._t = _emtrack._Tracker(
            _gains(gains),
            method,
            hemisphere,
            _model(model),
            str(noise_sigma),
            float(distortion_threshold),
            output_frame,
            bool(correction),
            capture,
        )

    def push_matrices(self, s: Any) -> Solution:
        """Solves the next signal matrices ((N, 3, 3) or (3, 3)) of the stream."""
        a, single = _batch(s, (3, 3), "s")
        return Solution._of(self._t.push_matrices(a), single)

    def push_samples(self, samples: Any) -> Solution:
        """Tracks the next raw samples (n_samples, channels): one record per frame
        (frequency division: per window) completed by them (with ``frame`` and
        ``t_s``); the rest waits for the next push."""
        a = _float_array(samples, "samples")
        if a.ndim != 2:
            raise ValueError(f"samples: expected an array of shape (n_samples, channels), got {a.shape}")
        return Solution._of(self._t.push_samples(a))

    def reset(self) -> None:
        """Forgets the stream: the next record starts from the configured hemisphere."""
        self._t.reset()

    @property
    def frames(self) -> int:
        """Frames tracked so far by :meth:`push_samples`."""
        return self._t.frames


# Calibrations and several sensors (a tracker configuration); imported last: they build
# on the helpers and classes above.
from ._calibrate import (  # noqa: E402
    calibrate_phase,
    calibrate_pivot,
    calibrate_points,
    calibrate_stage,
    calibrate_three_point,
    register,
)
from ._sensors import SensorSolution, SensorTracker  # noqa: E402
