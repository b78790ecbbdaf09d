"""The extension module (Rust, PyO3). Use the wrappers of ``emtrack`` instead."""

from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import numpy.typing as npt

__version__: str

class EmtrackError(Exception):
    """A runtime failure of emtrack, with the command line's message."""

class CoilModel:
    """A characterized coil model (a coil file) with its stage frames, workspace and
    correction when the file has them."""

    @staticmethod
    def from_toml(text: str, name: str = "<string>") -> "CoilModel": ...
    def to_toml(self) -> str: ...
    def save(self, path: str) -> None: ...
    @property
    def gains(self) -> npt.NDArray[np.float64]: ...
    @property
    def has_stage(self) -> bool: ...
    @property
    def has_correction(self) -> bool: ...
    @property
    def workspace(self) -> Optional[Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]: ...
    @property
    def name(self) -> str: ...
    @property
    def report(self) -> Optional[Dict[str, Any]]:
        """The figures of ``calibrate_stage`` (None for a model read from a file)."""

class Calibration:
    """A calibration file: gains, optional transmitter offset and phases."""

    @staticmethod
    def from_toml(text: str, name: str = "<string>") -> "Calibration": ...
    def to_toml(self) -> str: ...
    def save(self, path: str) -> None: ...
    @property
    def gains(self) -> npt.NDArray[np.float64]: ...
    @property
    def transmitter_offset_m(self) -> Optional[npt.NDArray[np.float64]]: ...
    @property
    def phase_deg(self) -> Optional[Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]: ...

class _Tracker:
    def __init__(
        self,
        gains: Any,
        method: str,
        hemisphere: str,
        model: Optional[CoilModel],
        noise_sigma: str,
        distortion_threshold: float,
        output_frame: str,
        correction: bool,
        capture: Optional[Dict[str, Any]],
    ) -> None: ...
    def push_matrices(self, s: npt.NDArray[np.float64]) -> Dict[str, Any]: ...
    def push_samples(self, samples: npt.NDArray[np.float64]) -> Dict[str, Any]: ...
    def reset(self) -> None: ...
    @property
    def frames(self) -> int: ...

class _SensorTracker:
    """The sensors of a tracker configuration (``emtrack.SensorTracker``)."""

    def __init__(
        self,
        tracker_config: str,
        gains: str,
        method: str,
        hemisphere: str,
        noise_sigma: str,
        distortion_threshold: float,
        output_frame: str,
        registration: Optional[str],
        capture: Optional[Dict[str, Any]],
    ) -> None: ...
    def push_matrices(self, s: npt.NDArray[np.float64]) -> List[Dict[str, Any]]: ...
    def push_samples(self, samples: npt.NDArray[np.float64]) -> List[Dict[str, Any]]: ...
    def reset(self) -> None: ...
    @property
    def sensors(self) -> List[str]: ...
    @property
    def channels(self) -> List[int]: ...
    @property
    def frames(self) -> int: ...

def solve(
    s: npt.NDArray[np.float64],
    gains: Any,
    method: str,
    hemisphere: str,
    model: Optional[CoilModel],
    noise_sigma: str,
    distortion_threshold: float,
    output_frame: str,
    correction: bool,
    threads: Optional[int],
) -> Dict[str, Any]: ...
def signal_matrix(
    position_m: npt.NDArray[np.float64],
    quat_wxyz: npt.NDArray[np.float64],
    gains: Any,
    model: Optional[CoilModel],
) -> npt.NDArray[np.float64]: ...
def cramer_rao(
    position_m: npt.NDArray[np.float64],
    quat_wxyz: npt.NDArray[np.float64],
    sigma: float,
    gains: Any,
    model: Optional[CoilModel],
) -> Dict[str, npt.NDArray[np.float64]]: ...
def demodulate(
    samples: npt.NDArray[np.float64],
    sample_rate: float,
    carrier_hz: float,
    slot_samples: int,
    settle_samples: int,
    frame_offset: int,
    full_scale: float,
    idle_slot: bool,
    sync: str,
    receiver_channels: Tuple[int, int, int],
    reference_channel: Optional[int],
    reference_amplitude: float,
    detector: str,
    phase: Any,
    gains: Any,
    multiplex: str = "tdm",
    carriers_hz: Optional[List[float]] = None,
    window_samples: Optional[int] = None,
    hop_samples: Optional[int] = None,
) -> Dict[str, Any]: ...
def calibrate_three_point(
    s: npt.NDArray[np.float64], a_m: float, b_m: float, offset_z_sign: str, allow_zero_dx: bool, source: str
) -> Calibration: ...
def calibrate_points(
    position_m: npt.NDArray[np.float64],
    quat_wxyz: npt.NDArray[np.float64],
    s: npt.NDArray[np.float64],
    rank_one: bool,
    fit_offset: bool,
    weights: str,
    keep_outliers: bool,
    source: str,
) -> Calibration: ...
def calibrate_stage(
    records: List[str],
    coils: Optional[str],
    signal: str,
    force: bool,
    max_residual: float,
    keep_outliers: bool,
    weights: str,
    correction: bool,
    workspace_margin_m: float,
) -> CoilModel: ...
def calibrate_phase(
    samples: npt.NDArray[np.float64],
    sample_rate: float,
    carrier_hz: float,
    slot_samples: int,
    settle_samples: int,
    frame_offset: int,
    full_scale: float,
    idle_slot: bool,
    sync: str,
    receiver_channels: Tuple[int, int, int],
    reference_channel: Optional[int],
    reference_amplitude: float,
    detector: str,
    gains: Any,
    source: str,
) -> Dict[str, Any]: ...
def load_coils(path: str) -> CoilModel: ...
def load_calibration(path: str) -> Calibration: ...
def read_stage_records(path: str, signal: str = "s") -> Dict[str, npt.NDArray[Any]]: ...
def pose_angles(
    position_m: npt.NDArray[np.float64], attitude: npt.NDArray[np.float64]
) -> Dict[str, npt.NDArray[np.float64]]: ...
def calibrate_pivot(
    position_m: npt.NDArray[np.float64],
    quat_wxyz: npt.NDArray[np.float64],
    min_swing_deg: float,
    source: str,
) -> Dict[str, Any]: ...
def register(
    tracker_m: npt.NDArray[np.float64], lab_m: npt.NDArray[np.float64], source: str
) -> Dict[str, Any]: ...
def read_sequence(path: str) -> Dict[str, Any]: ...
def write_sequence(
    path: str,
    timestamp_s: npt.NDArray[np.float64],
    transforms: List[Tuple[str, npt.NDArray[np.float64], npt.NDArray[np.float64], List[bool]]],
) -> int: ...
