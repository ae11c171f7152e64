"""MAVLink 2 signing keys and settings."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

SIGNING_KEY_LEN_BYTES = 32
_HEX_KEY_RE = re.compile(r"^[0-9a-fA-F]{64}$")


def load_signing_key(path: str | Path) -> bytes:
    """Read a 32-byte MAVLink 2 signing key from a file.

    Accepts 64 hexadecimal characters (surrounding whitespace ignored) or exactly 32 raw bytes.
    Errors name the file and what was found.
    """
    data = Path(path).read_bytes()
    text = data.strip()
    if _HEX_KEY_RE.match(text.decode("ascii", errors="replace")):
        return bytes.fromhex(text.decode("ascii"))
    if len(data) == SIGNING_KEY_LEN_BYTES:
        return data
    raise ValueError(
        f"signing key file {path}: expected 64 hex characters or "
        f"{SIGNING_KEY_LEN_BYTES} raw bytes, found {len(data)} bytes"
    )


@dataclass(frozen=True)
class SigningConfig:
    """How a link signs and checks MAVLink 2 traffic.

    Everything sent is signed. `accept_unsigned_incoming`: vehicles that check our signatures may
    still send unsigned telemetry (a PX4 or ArduPilot with a key only *requires* signed input), so
    by default unsigned incoming messages are accepted; messages that carry a *wrong* signature
    are always rejected. Set it False to require signed telemetry too.
    """

    key: bytes
    accept_unsigned_incoming: bool = True

    def __post_init__(self) -> None:
        if len(self.key) != SIGNING_KEY_LEN_BYTES:
            raise ValueError(
                f"signing key must be {SIGNING_KEY_LEN_BYTES} bytes, got {len(self.key)}"
            )

    @classmethod
    def from_file(cls, path: str | Path, *, accept_unsigned_incoming: bool = True) -> SigningConfig:
        return cls(load_signing_key(path), accept_unsigned_incoming=accept_unsigned_incoming)
