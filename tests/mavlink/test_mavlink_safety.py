"""Setpoint clamping: area box, height band, max step."""

from __future__ import annotations

import math

import pytest

from uavctl.mavlink.safety import AreaBox, clamp_setpoint

AREA = AreaBox(0.0, 1000.0, 0.0, 500.0)
BAND = (20.0, 120.0)


def test_inside_is_unchanged() -> None:
    out = clamp_setpoint(
        (100.0, 100.0, 50.0), (95.0, 100.0, 50.0), area=AREA, height_band_m=BAND, max_step_m=10
    )
    assert out.xyz_m == (100.0, 100.0, 50.0) and not out.modified


def test_box_and_band() -> None:
    out = clamp_setpoint((-5.0, 600.0, 500.0), None, area=AREA, height_band_m=BAND, max_step_m=10)
    assert out.xyz_m == (0.0, 500.0, 120.0)
    assert out.clamped_to_area and out.clamped_to_band and not out.step_limited


def test_step_limit_along_line() -> None:
    out = clamp_setpoint(
        (200.0, 100.0, 50.0), (100.0, 100.0, 50.0), area=AREA, height_band_m=BAND, max_step_m=25
    )
    assert out.xyz_m == pytest.approx((125.0, 100.0, 50.0))
    assert out.step_limited and not out.clamped_to_area


def test_outside_vehicle_moves_back_without_jump() -> None:
    current = (-50.0, 100.0, 50.0)
    out = clamp_setpoint(
        (-100.0, 100.0, 50.0), current, area=AREA, height_band_m=BAND, max_step_m=20
    )
    assert out.xyz_m == pytest.approx((-30.0, 100.0, 50.0))
    assert math.dist(out.xyz_m, current) <= 20.0 + 1e-9


def test_nan_current_skips_step_and_nan_target_raises() -> None:
    out = clamp_setpoint(
        (900.0, 100.0, 50.0), (math.nan, 0.0, 0.0), area=AREA, height_band_m=BAND, max_step_m=1
    )
    assert out.xyz_m == (900.0, 100.0, 50.0)
    with pytest.raises(ValueError, match="non-finite"):
        clamp_setpoint((math.nan, 0.0, 0.0), None, area=AREA, height_band_m=BAND, max_step_m=1)
