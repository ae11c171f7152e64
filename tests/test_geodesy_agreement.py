"""The controller (uavctl.mavlink.frames) and the vehicles (flight_sim.geodesy) agree on WGS-84.

Both sides use pymap3d (each imports it itself: flight_sim never imports uavctl); the vehicle
side's per-tick forward conversion is a closed form for speed and must equal pymap3d. Checked over
every shipped scenario's area (an 11 × 11 grid, heights 0–400 m, home at UAV 0's launch point).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pymap3d
import pytest

from flight_sim.geodesy import LocalFrame
from flight_sim.geodesy import ecef_to_geodetic as sim_ecef_to_geodetic
from uavctl.mavlink.frames import LocalNedFrame, ScenarioFrame, geodetic_to_ecef
from uavctl.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "scenarios").glob("*.toml"))
MM = 1e-3


def _points(path: Path):
    s = load_scenario(path)
    o = s.origin
    frame = ScenarioFrame(o.latitude_deg, o.longitude_deg, o.altitude_m)
    home = frame.xy_to_geodetic(*map(float, s.launch_xy_m[0]), 0.0)
    pts = [
        frame.xy_to_geodetic(float(x), float(y), h)
        for x in np.linspace(0.0, s.width_m, 11)
        for y in np.linspace(0.0, s.height_m, 11)
        for h in (0.0, 100.0, 200.0, 400.0)
    ]
    return home, pts


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_both_sides_agree_to_the_millimetre(path: Path) -> None:
    home, points = _points(path)
    sim, ctl = LocalFrame(*home), LocalNedFrame(*home)
    worst_ned = worst_geo = 0.0
    for geo in points:
        ned_sim = np.array(sim.ned_from_geodetic(*geo))
        ned_ctl = np.array(ctl.geodetic_to_ned(*geo))
        worst_ned = max(worst_ned, float(np.linalg.norm(ned_sim - ned_ctl)))
        back_sim = sim.geodetic_from_ned(*ned_ctl)
        back_ctl = ctl.ned_to_geodetic(*ned_ctl)
        gap = np.linalg.norm(geodetic_to_ecef(*back_sim) - geodetic_to_ecef(*back_ctl))
        worst_geo = max(worst_geo, float(gap))
    assert worst_ned < MM, f"NED differs by {worst_ned / MM:.3g} mm"
    assert worst_geo < MM, f"geodetic differs by {worst_geo / MM:.3g} mm"


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_vehicle_hot_path_equals_pymap3d(path: Path) -> None:
    home, points = _points(path)
    sim = LocalFrame(*home)
    for geo in points:
        want = np.array(pymap3d.geodetic2ned(*geo, *home), dtype=float)
        np.testing.assert_allclose(sim.ned_from_geodetic(*geo), want, rtol=0, atol=1e-6)


def test_round_trip_far_from_home_and_near_the_pole() -> None:
    for lat, lon, alt in [(48.46, -123.31, 30.0), (89.999, 10.0, 500.0), (-33.9, 151.2, -20.0)]:
        x, y, z = pymap3d.geodetic2ecef(lat, lon, alt)
        got = sim_ecef_to_geodetic(float(x), float(y), float(z))
        np.testing.assert_allclose(got, (lat, lon, alt), atol=1e-9)
