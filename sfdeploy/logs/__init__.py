"""Log formats: sfdeploy flight logs (CSV + YAML sidecar) and readers for other vehicles' logs."""

from .flight_log import OPTIONAL_COLUMNS, REQUIRED_COLUMNS, FlightLog, FlightLogWriter, read_flight_log

__all__ = ["OPTIONAL_COLUMNS", "REQUIRED_COLUMNS", "FlightLog", "FlightLogWriter", "read_flight_log"]
