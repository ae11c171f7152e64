"""MAVLink 2 on one pymavlink connection, without pymavlink's process-wide switch.

pymavlink picks MAVLink 1 or 2 from the MAVLINK20 environment variable when a dialect module is
loaded (`mavutil.set_dialect`, also called by `mavlink_connection(dialect=...)`), and a
connection that hears a MAVLink 2 packet first sets that variable for the whole process. A
library must not change its host process like that, so `mavlink2_connection` gives the one
connection its own MAVLink 2 packer/parser from the v20 dialect module instead: opening a link
leaves `os.environ` and pymavlink's global dialect as they were, whoever opens it.
"""

from __future__ import annotations

import importlib
from typing import Any

from pymavlink import mavutil


def mavlink2_connection(
    url: str, *, dialect: str, source_system: int, source_component: int, **kwargs: Any
) -> Any:
    """`mavutil.mavlink_connection(url, ...)` that speaks MAVLink 2 (signing, extensions).

    Raises ValueError for an unknown dialect, OSError when the URL cannot be opened.
    """
    try:
        module = importlib.import_module(f"pymavlink.dialects.v20.{dialect}")
    except ImportError:
        raise ValueError(f"unknown MAVLink dialect {dialect!r}") from None
    # no dialect= here: that would call mavutil.set_dialect, a global change
    conn = mavutil.mavlink_connection(
        url, source_system=source_system, source_component=source_component, **kwargs
    )
    conn.mav = module.MAVLink(conn, srcSystem=source_system, srcComponent=source_component)
    conn.mav.robust_parsing = conn.robust_parsing
    # already MAVLink 2: pymavlink's auto-switch (which sets MAVLINK20 globally) stays off
    conn.WIRE_PROTOCOL_VERSION = "2.0"
    conn.first_byte = False
    return conn
