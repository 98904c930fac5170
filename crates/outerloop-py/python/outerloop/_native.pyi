"""Type stubs of the compiled module `outerloop._native` (the Rust side of the package)."""

from os import PathLike
from typing import Any, Dict, List, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike[str]]
_Vec = npt.ArrayLike

__version__: str
ROBOT_NAMES: str

class OuterloopError(ValueError):
    """An error of outerloop: the message names the file, field and value."""

class Robot:
    """A robot arm: kinematics and joint limits (m, rad)."""

    def __init__(
        self,
        name: Optional[str] = None,
        *,
        urdf: Optional[_Path] = None,
        base: Optional[str] = None,
        tip: Optional[str] = None,
    ) -> None: ...
    @property
    def name(self) -> str: ...
    @property
    def description(self) -> str: ...
    @property
    def ik_method(self) -> str: ...
    @property
    def limits(self) -> npt.NDArray[np.float64]:
        """6×2: [min, max] per joint, rad."""
    @property
    def max_speed(self) -> npt.NDArray[np.float64]: ...
    @property
    def home(self) -> Optional[npt.NDArray[np.float64]]: ...
    def fk(self, q: _Vec) -> npt.NDArray[np.float64]:
        """Flange pose in the base for joints q (rad): 4×4, m."""
    def fk_xyz_quat(self, q: _Vec) -> npt.NDArray[np.float64]:
        """Flange pose as [x, y, z, qw, qx, qy, qz]."""
    def within_limits(self, q: _Vec) -> bool: ...
    def ik(
        self, pose: _Vec, near: Optional[_Vec] = None, *, within_limits: bool = False
    ) -> List[npt.NDArray[np.float64]]:
        """Every solution of a 4×4 or [x, y, z, qw, qx, qy, qz] pose; nearest first with near."""
    def ik_nearest(self, pose: _Vec, near: _Vec) -> npt.NDArray[np.float64]: ...

class Sample:
    """One sensor sample (capture and arrival instants in ns)."""

    @staticmethod
    def position(
        s: _Vec, capture_ns: int, *, sensor: int = 0, arrival_ns: Optional[int] = None
    ) -> Sample: ...
    @staticmethod
    def wrench(
        w: _Vec, capture_ns: int, *, sensor: int = 0, arrival_ns: Optional[int] = None
    ) -> Sample: ...
    @staticmethod
    def lost(capture_ns: int, *, sensor: int = 0, arrival_ns: Optional[int] = None) -> Sample: ...
    @property
    def sensor(self) -> int: ...
    @property
    def capture_ns(self) -> int: ...
    @property
    def arrival_ns(self) -> Optional[int]: ...
    @property
    def kind(self) -> str: ...
    @property
    def values(self) -> List[float]: ...

class SensorSender:
    """OLS1 datagrams to a running `outerloop drive` (its rsi.sensor_listen address)."""

    def __init__(self, address: str = "127.0.0.1:49153", sensor: int = 0) -> None: ...
    @property
    def address(self) -> str: ...
    def send_position(
        self, s: _Vec, *, age_ns: Optional[int] = None, capture_ipoc_ms: Optional[float] = None
    ) -> int: ...
    def send_wrench(
        self, w: _Vec, *, age_ns: Optional[int] = None, capture_ipoc_ms: Optional[float] = None
    ) -> int: ...
    def send_lost(
        self, *, age_ns: Optional[int] = None, capture_ipoc_ms: Optional[float] = None
    ) -> int: ...
    @staticmethod
    def format_position(
        s: _Vec,
        *,
        sensor: int = 0,
        age_ns: Optional[int] = None,
        capture_ipoc_ms: Optional[float] = None,
    ) -> str: ...

class Law:
    """A scenario's law, stepped from the caller's loop (see outerloop.Law)."""

    def __init__(
        self,
        path: Optional[str] = None,
        json: Optional[str] = None,
        index: Optional[int] = None,
        name: Optional[str] = None,
        spec: Optional[str] = None,
        drive: Optional[str] = None,
    ) -> None: ...
    @property
    def name(self) -> str: ...
    @property
    def cycle_ns(self) -> int: ...
    @property
    def start_joints(self) -> npt.NDArray[np.float64]: ...
    @property
    def spec(self) -> Dict[str, Any]: ...
    @property
    def x_desired(self) -> npt.NDArray[np.float64]: ...
    @property
    def holding(self) -> bool: ...
    @property
    def cycles(self) -> int: ...
    def reset(self, q0: Optional[_Vec] = None, t0_ns: int = 0) -> None: ...
    def step(
        self, actual_joints: Optional[_Vec], t_ns: int, samples: Sequence[Sample] = ...
    ) -> npt.NDArray[np.float64]: ...

def default_scenario_toml() -> str: ...
def scenario_dict(path: Optional[str] = None) -> Dict[str, Any]: ...
def check_scenario(path: Optional[str] = None, json: Optional[str] = None) -> List[str]: ...
def run(
    path: Optional[str] = None,
    json: Optional[str] = None,
    laws: Optional[List[str]] = None,
    out: Optional[str] = None,
    plots: bool = True,
) -> List[Dict[str, Any]]: ...
def sweep(
    field: str,
    values: List[str],
    path: Optional[str] = None,
    json: Optional[str] = None,
    laws: Optional[List[str]] = None,
) -> List[List[Dict[str, Any]]]: ...
def certify(path: Optional[str] = None, json: Optional[str] = None) -> List[Dict[str, Any]]: ...
def identify(
    log: str,
    law: Optional[str] = None,
    max_n_d: int = 20,
    ridge: float = 1e-9,
    out: Optional[str] = None,
) -> Dict[str, Any]: ...
def fit_predictor(
    run_dir: str,
    scenario: Optional[str] = None,
    law: Optional[str] = None,
    n_p: int = 10,
    n_d: int = 20,
    latency_cycles: Optional[int] = None,
    ridge: float = 1e-6,
    out: Optional[str] = None,
) -> Dict[str, Any]: ...
def plot_log(log: str, out: str, radial: bool = False) -> None: ...
def excite(
    out: str,
    path: Optional[str] = None,
    json: Optional[str] = None,
    duration_s: float = 60.0,
    torque_nm: float = 0.0,
) -> str: ...
