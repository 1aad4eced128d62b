"""snmnn: spectrally normalised memory neuron networks for GPS-denied multirotors."""

from snmnn import evaluate, geodesy
from snmnn._core import TrainingError, __version__
from snmnn.estimator import Estimator
from snmnn.logs import FlightLog, LogError, load_log, split_flights
from snmnn.mnn import SNMNN

__all__ = [
    "SNMNN",
    "Estimator",
    "FlightLog",
    "LogError",
    "TrainingError",
    "__version__",
    "evaluate",
    "geodesy",
    "load_log",
    "split_flights",
]
