"""Flight logs: the FlightLog container and one loader per file format."""

from snmnn.logs.flightlog import FlightLog, LogError, split_flights
from snmnn.logs.load import detect_format, load_log
from snmnn.logs.mavlink import read_dataflash, read_tlog, sniff_mavlink, write_tlog

__all__ = [
    "FlightLog",
    "LogError",
    "detect_format",
    "load_log",
    "read_dataflash",
    "read_tlog",
    "sniff_mavlink",
    "split_flights",
    "write_tlog",
]
