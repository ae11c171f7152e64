"""No global side effects from library calls: the process environment and the working folder."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

# A fresh interpreter without MAVLINK20: a vehicle on a real UDP socket and a uavctl link to it.
_LINK_CHILD = textwrap.dedent(
    """
    import os, socket
    assert "MAVLINK20" not in os.environ
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as v2
    from uavctl.mavlink.connection import VehicleLink

    before = (mavutil.mavlink.WIRE_PROTOCOL_VERSION, mavutil.current_dialect)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(10.0)
    link = VehicleLink.open(f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", system_id=1)
    try:
        data, gcs = vehicle.recvfrom(4096)  # the controller's 1 Hz GCS heartbeat
        assert data[0] == 0xFD, f"not MAVLink 2: first byte {data[0]:#x}"
        mav = v2.MAVLink(None, srcSystem=1, srcComponent=1)
        hb = mav.heartbeat_encode(v2.MAV_TYPE_QUADROTOR, v2.MAV_AUTOPILOT_PX4, 0, 0, 4)
        for _ in range(5):
            vehicle.sendto(hb.pack(mav), gcs)  # MAVLink 2 from the vehicle: parsed as such
        state = link.wait_heartbeat(timeout_s=10.0)
        assert state.system_id == 1
    finally:
        link.close()
    assert "MAVLINK20" not in os.environ, "a library call set MAVLINK20"
    after = (mavutil.mavlink.WIRE_PROTOCOL_VERSION, mavutil.current_dialect)
    assert after == before, (before, after)
    print("ok")
    """
)


def test_a_mavlink_link_speaks_v2_without_touching_the_environment() -> None:
    env = {k: v for k, v in os.environ.items() if k != "MAVLINK20"}
    env["PYTHONPATH"] = str(ROOT)
    proc = subprocess.run(
        [sys.executable, "-c", _LINK_CHILD],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().endswith("ok")


def test_an_unknown_dialect_is_a_clear_error() -> None:
    from uavctl.mavlink.wire import mavlink2_connection

    with pytest.raises(ValueError, match="unknown MAVLink dialect 'klingon'"):
        mavlink2_connection("udpout:127.0.0.1:9", dialect="klingon", source_system=255,
                            source_component=190)  # fmt: skip


def test_initial_positions_cache_goes_where_it_is_told(tmp_path: Path, monkeypatch) -> None:
    import json

    from uavctl.scenario import load_scenario
    from uavctl.train import reference

    sc = load_scenario(ROOT / "scenarios/small.toml")
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setattr(reference, "_memo", {})
    pos = reference.initial_positions(sc, cache_dir=tmp_path / "given")
    files = list((tmp_path / "given").glob("initial_*.json"))
    assert len(files) == 1
    assert json.loads(files[0].read_text())["content_hash"] == sc.content_hash
    assert list(work.iterdir()) == []  # nothing relative to the working folder
    # a cached answer is read back, not recomputed
    monkeypatch.setattr(reference, "_memo", {})
    data = json.loads(files[0].read_text())
    data["initial_uav_xy_m"] = [[1.0, 2.0], [3.0, 4.0]]
    files[0].write_text(json.dumps(data))
    got = reference.initial_positions(sc, cache_dir=tmp_path / "given")
    assert got.tolist() == [[1.0, 2.0], [3.0, 4.0]]
    # the default: the user cache folder (XDG base directories), asked at each call
    monkeypatch.setattr(reference, "_memo", {})
    monkeypatch.delenv("UAVCTL_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    np.testing.assert_array_equal(reference.initial_positions(sc), pos)
    assert len(list((tmp_path / "xdg" / "uavctl").glob("initial_*.json"))) == 1
    monkeypatch.setattr(reference, "_memo", {})
    monkeypatch.setenv("UAVCTL_CACHE_DIR", str(tmp_path / "explicit"))
    reference.initial_positions(sc)
    assert len(list((tmp_path / "explicit").glob("initial_*.json"))) == 1
    assert list(work.iterdir()) == []
