"""Type stubs of the compiled core, snmnn._core."""

__version__: str

class TrainingError(RuntimeError): ...

# geodesy (src/python/geodesy.rs)
import numpy as np
from numpy.typing import NDArray

def geodesy_convert(
    transform: str,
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
from typing import Any

def simulate(
    pattern: str,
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
