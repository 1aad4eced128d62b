"""snmnn: spectrally normalised memory neuron networks for GPS-denied multirotors."""

from snmnn._core import TrainingError, __version__
from snmnn.logs import FlightLog, LogError, load_log, split_flights
from snmnn.mnn import SNMNN

__all__ = ["SNMNN", "FlightLog", "LogError", "TrainingError", "__version__", "load_log", "split_flights"]
