"""Logs: bus channels recorded into MCAP files (JSON + JSON Schema), read back into numpy, plotted."""

from ballu_rt.log.reader import ChannelLog, Log, read_log
from ballu_rt.log.writer import McapLogWriter

__all__ = ["ChannelLog", "Log", "McapLogWriter", "read_log"]
