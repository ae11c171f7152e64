"""Telemetry log (.tlog) writer: every MAVLink message received and sent, as mavlogdump.py reads.

Format: for each message, an 8-byte big-endian timestamp in microseconds since the Unix epoch,
then the message's raw bytes (signature included). Records are whole and flushed within
milliseconds of the call, so a killed process leaves a readable log.

The links' threads only stamp a record and hand it over (`queue.SimpleQueue.put`, no lock held
across I/O); one writer thread appends whatever has arrived with one write and one flush. With a
lock and a flush per record, 64 receiving threads and the setpoint streamer queued on that lock
and on the GIL behind each other's write syscalls (a quarter of the controller's samples at 64
vehicles), and the streamer fell to 5–8 Hz.
"""

from __future__ import annotations

import queue
import struct
import threading
import time
from pathlib import Path
from typing import BinaryIO

_TIMESTAMP = struct.Struct(">Q")


class TlogWriter:
    """Thread-safe .tlog writer shared by all links of a fleet (one writer thread)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._queue: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        self._closing = False
        self._close_lock = threading.Lock()
        self.records_written = 0
        self._thread = threading.Thread(target=self._run, name="tlog-writer", daemon=True)
        self._thread.start()

    def write(self, raw: bytes, time_s: float | None = None) -> None:
        """Append one message's raw bytes, stamped with `time_s` (Unix seconds; default now)."""
        if self._closing:
            return
        usec = int((time.time() if time_s is None else time_s) * 1e6)
        self._queue.put(_TIMESTAMP.pack(usec) + bytes(raw))

    def _run(self) -> None:
        done = False
        while not done:
            records = [self._queue.get()]  # blocks until a record (or the close marker) arrives
            while True:
                try:
                    records.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            done = any(r is None for r in records)
            data = [r for r in records if r is not None]
            if data and self._file is not None:
                self._file.write(b"".join(data))
                self._file.flush()
                self.records_written += len(data)

    def close(self) -> None:
        with self._close_lock:
            if self._closing:
                return
            self._closing = True
        self._queue.put(None)
        self._thread.join()
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
