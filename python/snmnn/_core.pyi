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
