"""Telemetry log (.tlog) writer: every MAVLink message received and sent, as mavlogdump.py reads.

Format: for each message, an 8-byte big-endian timestamp in microseconds since the Unix epoch,
then the message's raw bytes (signature included). Each record is flushed as written, so a killed
process leaves a readable log.
"""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path
from typing import BinaryIO

_TIMESTAMP = struct.Struct(">Q")


class TlogWriter:
    """Thread-safe .tlog writer shared by all links of a fleet."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._lock = threading.Lock()
        self.records_written = 0

    def write(self, raw: bytes, time_s: float | None = None) -> None:
        """Append one message's raw bytes, stamped with `time_s` (Unix seconds; default now)."""
        usec = int((time.time() if time_s is None else time_s) * 1e6)
        with self._lock:
            if self._file is None:
                return
            self._file.write(_TIMESTAMP.pack(usec) + bytes(raw))
            self._file.flush()
            self.records_written += 1

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                self._file.close()
                self._file = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
