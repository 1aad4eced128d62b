"""Type stubs of the compiled core, snmnn._core."""

from collections.abc import Sequence
from typing import Any, final

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from snmnn.literals import FeatureSet, Norm, Optimizer, Pattern, Transform

__version__: str
#: Largest ``power_iterations`` per update the core accepts.
MAX_POWER_ITERATIONS: int
#: The factor by which a loaded W or Q may exceed gamma^(1/L) in spectral norm before it is refused.
LOAD_NORM_SLACK: float
__all__ = [
    "LOAD_NORM_SLACK",
    "MAX_POWER_ITERATIONS",
    "ODOMETRY_STATES",
    "Eq1State",
    "Eq1Stepper",
    "FeatureRow",
    "Mnn",
    "Odometry",
    "OdometryStep",
    "TrainingError",
    "__version__",
    "eq1_acceleration",
    "eq1_rollout",
    "eq1_rollout_windows",
    "exogenous_rows",
    "geodesy_convert",
    "map_project",
    "map_reproject",
    "sim_defaults",
    "simulate",
]

class TrainingError(RuntimeError): ...

@final
class Mnn:
    """The memory neuron network core. Use ``snmnn.SNMNN``, which wraps it."""

    def __new__(
        cls,
        n_inputs: int,
        n_outputs: int,
        hidden: Sequence[int],
        gamma: float | None,
        norm: Norm,
        power_iterations: int,
        output_memory: bool,
        seed: int,
    ) -> Mnn: ...
    def fit_epoch(
        self,
        x: npt.NDArray[np.float64],
        y: npt.NDArray[np.float64],
        segments: Sequence[int] | None,
        lr: float,
        lr_memory: float,
        shuffle: bool,
        epoch: int,
        *,
        optimizer: Optimizer = "sgd",
        beta1: float | None = None,
        beta2: float | None = None,
        eps: float | None = None,
    ) -> float: ...
    def fit_epoch_multistep(
        self,
        x: npt.NDArray[np.float64],
        y: npt.NDArray[np.float64],
        segments: Sequence[int] | None,
        window: int,
        stride: int,
        fb_cols: Sequence[int],
        fb_out: Sequence[int],
        fb_d: Sequence[float],
        fb_alpha: Sequence[float],
        fb_beta: Sequence[float],
        lr: float,
        lr_memory: float,
        shuffle: bool,
        epoch: int,
        *,
        optimizer: Optimizer = "sgd",
        beta1: float | None = None,
        beta2: float | None = None,
        eps: float | None = None,
    ) -> float: ...
    def multistep_loss(
        self,
        x: npt.NDArray[np.float64],
        y: npt.NDArray[np.float64],
        segments: Sequence[int] | None,
        window: int,
        stride: int,
        fb_cols: Sequence[int],
        fb_out: Sequence[int],
        fb_d: Sequence[float],
        fb_alpha: Sequence[float],
        fb_beta: Sequence[float],
    ) -> float: ...
    def predict_free(
        self,
        x: npt.NDArray[np.float64],
        segments: Sequence[int] | None,
        start: Sequence[int],
        fb_cols: Sequence[int],
        fb_out: Sequence[int],
        fb_d: Sequence[float],
        fb_alpha: Sequence[float],
        fb_beta: Sequence[float],
    ) -> npt.NDArray[np.float64]: ...
    def predict(
        self, x: npt.NDArray[np.float64], segments: Sequence[int] | None = None
    ) -> npt.NDArray[np.float64]: ...
    def reset(self) -> None: ...
    def rollout(self, exo: npt.NDArray[np.float64], prev0: npt.ArrayLike, x_mean: npt.ArrayLike,
                x_std: npt.ArrayLike, y_mean: npt.ArrayLike, y_std: npt.ArrayLike,
                delta: bool) -> npt.NDArray[np.float64]: ...
    def step(self, x: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]: ...
    def spectral_norms(self) -> list[tuple[float, float]]: ...
    def lipschitz_bound(self) -> float: ...
    def get_params(self) -> dict[str, npt.NDArray[Any]]: ...
    def set_params(self, params: dict[str, npt.NDArray[Any]]) -> None: ...
    def config(self) -> dict[str, Any]: ...

# geodesy (src/python/geodesy.rs)

def geodesy_convert(
    transform: Transform,
    points: NDArray[np.float64],
    origin: tuple[float, float, float] | None,
    a: float,
    f: float,
    *,
    degrees: bool = True,
    name: str = "points",
    threads: int | None = None,
) -> NDArray[np.float64]: ...
def map_project(
    latlon: NDArray[np.float64],
    lat0: float,
    lon0: float,
    *,
    degrees: bool = True,
    name: str = "latlon",
    threads: int | None = None,
) -> NDArray[np.float64]: ...
def map_reproject(
    xy: NDArray[np.float64],
    lat0: float,
    lon0: float,
    *,
    degrees: bool = True,
    name: str = "xy",
    threads: int | None = None,
) -> NDArray[np.float64]: ...

# Simulator (src/python/sim.rs)

def simulate(
    pattern: Pattern,
    duration_s: float,
    seed: int,
    *,
    rate_hz: float = 50.0,
    sim_hz: float = 500.0,
    h0: float = 920.0,
    vehicle: dict[str, Any] | None = None,
    wind: dict[str, Any] | None = None,
    noise: dict[str, float] | None = None,
    pattern_opts: dict[str, float] | None = None,
    calm: bool = False,
    noiseless: bool = False,
    mag_field: tuple[float, float, float] | None = None,
) -> dict[str, Any]: ...
def sim_defaults() -> dict[str, Any]: ...

# Odometry filter (src/python/odometry.rs)

ODOMETRY_STATES: int

@final
class Odometry:
    """The odometry filter over one flight's native-rate streams. Use
    ``snmnn.odometry.OdometryEstimator``, which wraps it."""

    def __new__(
        cls,
        model: dict[str, Any],
        t: npt.NDArray[np.float64],
        acc: npt.NDArray[np.float64],
        quat: npt.NDArray[np.float64],
        rpm: npt.NDArray[np.float64],
        baro: npt.NDArray[np.float64] | None,
        x0: npt.NDArray[np.float64],
        p0: npt.NDArray[np.float64],
    ) -> Odometry: ...
    def model(self) -> dict[str, Any]: ...
    def reset(self, x0: npt.NDArray[np.float64], p0: npt.NDArray[np.float64]) -> None: ...
    @property
    def time(self) -> float: ...
    @property
    def cursor(self) -> int: ...
    def __len__(self) -> int: ...
    def state(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    def advance(self, t: float) -> None: ...
    def fuse_position(self, z: npt.NDArray[np.float64], std: float) -> None: ...
    def fuse_body_velocity(
        self, z: npt.NDArray[np.float64], cov: npt.NDArray[np.float64], gate: float = ...
    ) -> bool: ...
    @property
    def rejected(self) -> int: ...
    def run(
        self,
        times: npt.NDArray[np.float64],
        fixes: npt.NDArray[np.float64] | None = None,
        fix_std: float = 0.01,
        body: npt.NDArray[np.float64] | None = None,
        body_cov: npt.NDArray[np.float64] | None = None,
        body_gate: float = ...,
        record_state: bool = False,
    ) -> Any: ...

@final
class OdometryStep:
    """The odometry filter fed one native sample at a time (the live loop's).
    Use ``snmnn.odometry.OdometryEstimator.stream()``, which wraps it."""

    def __new__(
        cls,
        model: dict[str, Any],
        t: float,
        acc: npt.ArrayLike,
        quat: npt.ArrayLike,
        rpm: npt.ArrayLike,
        baro: float | None,
        x0: npt.NDArray[np.float64],
        p0: npt.NDArray[np.float64],
    ) -> OdometryStep: ...
    def reset(
        self,
        x0: npt.NDArray[np.float64],
        p0: npt.NDArray[np.float64],
        t: float,
        acc: npt.ArrayLike,
        quat: npt.ArrayLike,
        rpm: npt.ArrayLike,
        baro: float | None = None,
    ) -> None: ...
    def model(self) -> dict[str, Any]: ...
    @property
    def time(self) -> float: ...
    def state(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    def check(
        self,
        t: float,
        acc: npt.ArrayLike,
        quat: npt.ArrayLike,
        rpm: npt.ArrayLike,
        baro: float | None = None,
        fix: npt.ArrayLike | None = None,
        fix_std: float = 0.01,
    ) -> None: ...
    def step(
        self,
        t: float,
        acc: npt.ArrayLike,
        quat: npt.ArrayLike,
        rpm: npt.ArrayLike,
        baro: float | None = None,
        fix: npt.ArrayLike | None = None,
        fix_std: float = 0.01,
        body: npt.ArrayLike | None = None,
        body_cov: npt.NDArray[np.float64] | None = None,
        body_gate: float = ...,
    ) -> npt.NDArray[np.float64]: ...
    @property
    def rejected(self) -> int: ...

# Exogenous feature row (src/python/features.rs)

@final
class FeatureRow:
    """The streaming exogenous feature row of one flight (see snmnn.features)."""

    def __new__(cls, features: FeatureSet, omega_max: float) -> FeatureRow: ...
    @property
    def features(self) -> str: ...
    @property
    def omega_max(self) -> float: ...
    @property
    def width(self) -> int: ...
    def reset(self) -> None: ...
    def push(
        self,
        quat: npt.ArrayLike,
        rpm: npt.ArrayLike,
        out: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float64]: ...

def exogenous_rows(
    quat: npt.ArrayLike,
    rpm: npt.ArrayLike,
    features: FeatureSet,
    omega_max: float,
) -> NDArray[np.float64]: ...

# Eq. (1) and the hybrid stepper (src/python/physics.rs)

def eq1_acceleration(
    thrust: npt.ArrayLike, vel: npt.ArrayLike, *, c: float, k_d: float, g: float
) -> NDArray[np.float64]: ...
def eq1_rollout(
    t: npt.ArrayLike,
    pos: npt.ArrayLike,
    vel: npt.ArrayLike,
    thrust: npt.ArrayLike,
    j0: int,
    j1: int,
    *,
    c: float,
    k_d: float,
    g: float,
) -> NDArray[np.float64]: ...
def eq1_rollout_windows(
    t: npt.ArrayLike,
    pos: npt.ArrayLike,
    vel: npt.ArrayLike,
    thrust: npt.ArrayLike,
    windows: Sequence[tuple[int, int]],
    *,
    c: float,
    k_d: float,
    g: float,
) -> list[NDArray[np.float64]]: ...
@final
class Eq1Stepper:
    """The hybrid estimator's state over one flight (Eq. (1), residual, adaptation)."""

    def __new__(
        cls,
        t: npt.ArrayLike,
        pos: npt.ArrayLike,
        vel: npt.ArrayLike,
        thrust: npt.ArrayLike,
        *,
        c: float,
        k_d: float,
        g: float,
        velocity_gain: float = 0.0,
        adapt_n: int = 0,
        net: Mnn | None = None,
        exo: npt.ArrayLike | None = None,
        x_mean: npt.ArrayLike | None = None,
        x_std: npt.ArrayLike | None = None,
        y_mean: npt.ArrayLike | None = None,
        y_std: npt.ArrayLike | None = None,
    ) -> Eq1Stepper: ...
    def __len__(self) -> int: ...
    @property
    def next_k(self) -> int: ...
    @property
    def velocity(self) -> NDArray[np.float64]: ...
    @property
    def bias(self) -> NDArray[np.float64]: ...
    @property
    def last_output(self) -> NDArray[np.float64] | None: ...
    def reset(self) -> None: ...
    def step(self, k: int, prev_pos: npt.ArrayLike) -> NDArray[np.float64]: ...
    def warm(self, k: int) -> NDArray[np.float64]: ...
    def free(self, j0: int, j1: int | None = None) -> NDArray[np.float64]: ...
    def free_windows(self, windows: Sequence[tuple[int, int]]) -> list[NDArray[np.float64]]: ...
@final
class Eq1State:
    """The state Eq. (1) carries between samples on the caller's clock."""

    def __new__(
        cls, velocity: npt.ArrayLike, *, c: float, k_d: float, g: float, velocity_gain: float = 0.0
    ) -> Eq1State: ...
    @property
    def velocity(self) -> NDArray[np.float64]: ...
    @property
    def bias(self) -> NDArray[np.float64]: ...
    @property
    def last_output(self) -> NDArray[np.float64] | None: ...
    def set_bias(self, bias: npt.ArrayLike) -> None: ...
    def restart(self, velocity: npt.ArrayLike) -> None: ...
    def corrected_velocity(self, prev_pos: npt.ArrayLike) -> NDArray[np.float64]: ...
    def step(
        self,
        dt: float,
        thrust_prev: npt.ArrayLike,
        thrust: npt.ArrayLike,
        prev_pos: npt.ArrayLike,
        residual: npt.ArrayLike | None = None,
    ) -> NDArray[np.float64]: ...
