"""Transport of one vehicle: its UDP socket, MAVLink 2 framing and signing, and who hears it.

Every datagram goes through a fresh parse; anything malformed (bad CRC, truncated, unknown id,
parser errors) or wrongly signed is dropped and counted, never raised. Telemetry goes to the
configured targets plus every address that sent a valid message (up to ``MAX_PEERS``).
"""

from __future__ import annotations

import errno
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

M = mavutil.mavlink
COMPONENT_ID = M.MAV_COMP_ID_AUTOPILOT1
# Seconds between the Unix epoch and the MAVLink signing epoch (2015-01-01).
SIGNING_EPOCH_S = 1420070400
MAX_PEERS = 8
MAX_DATAGRAMS_PER_POLL = 64


def load_signing_key(path: str) -> bytes:
    """A 32-byte MAVLink 2 signing key: a file of 64 hex characters (whitespace ignored) or
    exactly 32 raw bytes."""
    with open(path, "rb") as handle:
        data = handle.read()
    text = b"".join(data.split())
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (ValueError, UnicodeDecodeError):
            pass
    if len(data) == 32:
        return data
    raise ValueError(
        f"--signing-key {path!r}: expected 64 hex characters or 32 raw bytes, got {len(data)} bytes"
    )


@dataclass(slots=True)
class Counters:
    """What the endpoint received and what it dropped, by reason."""

    datagrams: int = 0
    messages: int = 0
    malformed: int = 0  # bad CRC, truncated, bad prefix, unknown message id, parser errors
    bad_signature: int = 0  # unsigned or wrongly signed while a key is set
    wrong_target: int = 0
    rejected_setpoints: int = 0
    commands: int = 0
    unsupported_commands: int = 0
    fence_clamps: int = 0
    send_errors: int = 0
    input_errors: int = 0  # valid messages whose handling raised (also counted as malformed)


MessageHandler = Callable[[mavlink2.MAVLink_message], None]


class Link:
    """One bound UDP socket speaking MAVLink 2 as ``system_id`` / autopilot component."""

    def __init__(
        self,
        system_id: int,
        bind_host: str,
        bind_port: int,
        targets: list[tuple[str, int]],
        signing_key: bytes | None,
        counters: Counters,
    ) -> None:
        self.counters = counters
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        try:
            self.sock.bind((bind_host, bind_port))
        except OSError as exc:
            self.sock.close()
            why = f"cannot bind {bind_host}:{bind_port}: {exc.strerror}"
            raise OSError(exc.errno, why) from exc
        self.address = self.sock.getsockname()
        self._targets = list(targets)
        self._peers: list[tuple[str, int]] = []
        self._destinations = list(self._targets)
        self.mav_out = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=COMPONENT_ID)
        self.mav_in = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=COMPONENT_ID)
        self.mav_in.robust_parsing = True
        if signing_key is not None:
            now_ts = int((time.time() - SIGNING_EPOCH_S) * 100_000)
            for mav in (self.mav_out, self.mav_in):
                mav.signing.secret_key = signing_key
                mav.signing.timestamp = now_ts
                mav.signing.link_id = 0
            self.mav_out.signing.sign_outgoing = True

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()

    def send(self, msg: mavlink2.MAVLink_message) -> None:
        mav = self.mav_out
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        sendto = self.sock.sendto
        for dest in self._destinations:
            try:
                sendto(buf, dest)
            except OSError:
                # Nobody listening (ICMP port unreachable) or a full buffer: telemetry is lossy.
                self.counters.send_errors += 1

    def send_frames(self, frames: list[bytes]) -> None:
        """Send frames packed at the sequence numbers after ``mav_out.seq``, one datagram each,
        in order (the caller has advanced ``mav_out.seq`` past them)."""
        sendto = self.sock.sendto
        destinations = self._destinations
        for frame in frames:
            for dest in destinations:
                try:
                    sendto(frame, dest)
                except OSError:
                    self.counters.send_errors += 1

    @property
    def signing(self) -> bool:
        return bool(self.mav_out.signing.sign_outgoing)

    def poll(self, on_message: MessageHandler, on_error: Callable[[Exception], None]) -> None:
        """Read and handle every datagram waiting on the socket."""
        recv = self.sock.recvfrom
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = recv(2048)
            except BlockingIOError:
                return
            except OSError as exc:
                if exc.errno in (errno.ECONNREFUSED, errno.EAGAIN):
                    continue
                return
            self.handle_datagram(data, addr, on_message, on_error)

    def handle_datagram(
        self,
        data: bytes,
        addr: tuple[str, int],
        on_message: MessageHandler,
        on_error: Callable[[Exception], None],
    ) -> None:
        """Parse one datagram and hand every valid message to ``on_message``; never raises."""
        c = self.counters
        c.datagrams += 1
        mav = self.mav_in
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:  # any parser failure is a malformed datagram
            msgs = []
        truncated = mav.buf_len() > 0
        # A truncated message must not leak into the next datagram.
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        if not msgs or truncated:
            c.malformed += 1
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                reason = getattr(msg, "reason", "")
                if "signature" in str(reason).lower():
                    c.bad_signature += 1
                else:
                    c.malformed += 1
                continue
            c.messages += 1
            self._learn_peer(addr)
            try:
                on_message(msg)
            except Exception as exc:  # a bad field value must not stop the vehicle
                c.malformed += 1
                c.input_errors += 1
                on_error(exc)

    def _learn_peer(self, addr: tuple[str, int]) -> None:
        if addr in self._peers or addr in self._targets or len(self._peers) >= MAX_PEERS:
            return
        self._peers.append(addr)
        self._destinations = self._targets + self._peers
