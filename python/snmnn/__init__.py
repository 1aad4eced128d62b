"""snmnn: spectrally normalised memory neuron networks for GPS-denied multirotors."""

from snmnn import geodesy
from snmnn._core import TrainingError, __version__

__all__ = ["TrainingError", "__version__", "geodesy"]
