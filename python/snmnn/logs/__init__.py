"""Flight logs: the FlightLog container and one loader per file format."""

from snmnn.logs.flightlog import FlightLog, LogError, split_flights
from snmnn.logs.load import detect_format, load_log

__all__ = ["FlightLog", "LogError", "detect_format", "load_log", "split_flights"]
