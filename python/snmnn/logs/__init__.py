"""Flight logs: the FlightLog container and one loader per file format."""

from snmnn.logs.flightlog import FlightLog, LogError

__all__ = ["FlightLog", "LogError"]
