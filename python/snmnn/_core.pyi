"""Type stubs of the compiled core, snmnn._core."""

from collections.abc import Sequence
from typing import Any, final

import numpy as np
import numpy.typing as npt

__version__: str
__all__ = ["Mnn", "TrainingError", "__version__"]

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
        norm: str,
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
    ) -> float: ...
    def predict(
        self, x: npt.NDArray[np.float64], segments: Sequence[int] | None = None
    ) -> npt.NDArray[np.float64]: ...
    def reset(self) -> None: ...
    def step(self, x: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]: ...
    def spectral_norms(self) -> list[tuple[float, float]]: ...
    def lipschitz_bound(self) -> float: ...
    def get_params(self) -> dict[str, npt.NDArray[Any]]: ...
    def set_params(self, params: dict[str, npt.NDArray[Any]]) -> None: ...
    def config(self) -> dict[str, Any]: ...
