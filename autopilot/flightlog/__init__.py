"""Flight logs, vehicle side: MCAP recording (recorder), the on-disk list (log_store), download
over MAVLink (log_protocol), the live view. The format itself — topic names and schemas,
frames, reading back — is the base library's (quadsitl.flightlog)."""
from .recorder import NullRecorder, Recorder, RecorderStatus, log_file_name

__all__ = ["NullRecorder", "Recorder", "RecorderStatus", "log_file_name"]
