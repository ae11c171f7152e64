"""Setpoint safety: keep every commanded position inside the area, the altitude band and a
maximum step from where the vehicle is. Pure functions, scenario frame (x = east, y = north,
height = up, metres)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class AreaBox:
    """Axis-aligned scenario area, metres."""

    x_min_m: float
    x_max_m: float
    y_min_m: float
    y_max_m: float

    def __post_init__(self) -> None:
        if not (self.x_min_m <= self.x_max_m and self.y_min_m <= self.y_max_m):
            raise ValueError(f"empty area box {self}")


@dataclass(frozen=True)
class ClampedSetpoint:
    x_m: float
    y_m: float
    height_m: float
    clamped_to_area: bool
    clamped_to_band: bool
    step_limited: bool

    @property
    def xyz_m(self) -> tuple[float, float, float]:
        return self.x_m, self.y_m, self.height_m

    @property
    def modified(self) -> bool:
        return self.clamped_to_area or self.clamped_to_band or self.step_limited


def _clip(value: float, low: float, high: float) -> float:
    return min(max(value, low), high)


def clamp_setpoint(
    target_xyz_m: tuple[float, float, float],
    current_xyz_m: tuple[float, float, float] | None,
    *,
    area: AreaBox,
    height_band_m: tuple[float, float],
    max_step_m: float,
) -> ClampedSetpoint:
    """Clamp a target to the area and height band, then limit its distance from the current
    position to `max_step_m` (3-D, along the straight line).

    The box comes first, so when the vehicle is inside the box the result is too (the box is
    convex). A vehicle that is outside (e.g. blown out) gets a point at most `max_step_m` away on
    the way back, never a jump. Without a usable current position (None or NaN) the step limit is
    skipped. A non-finite target raises ValueError: there is no safe guess for it.
    """
    if not all(math.isfinite(v) for v in target_xyz_m):
        raise ValueError(f"non-finite setpoint {target_xyz_m}")
    low_m, high_m = height_band_m
    if low_m > high_m or max_step_m <= 0:
        raise ValueError(f"bad limits: height band {height_band_m}, max step {max_step_m}")
    x, y, h = target_xyz_m
    bx = _clip(x, area.x_min_m, area.x_max_m)
    by = _clip(y, area.y_min_m, area.y_max_m)
    bh = _clip(h, low_m, high_m)
    clamped_to_area = (bx, by) != (x, y)
    clamped_to_band = bh != h
    step_limited = False
    if current_xyz_m is not None and all(math.isfinite(v) for v in current_xyz_m):
        cx, cy, ch = current_xyz_m
        dx, dy, dh = bx - cx, by - cy, bh - ch
        distance_m = math.sqrt(dx * dx + dy * dy + dh * dh)
        if distance_m > max_step_m:
            scale = max_step_m / distance_m
            bx, by, bh = cx + dx * scale, cy + dy * scale, ch + dh * scale
            step_limited = True
    return ClampedSetpoint(bx, by, bh, clamped_to_area, clamped_to_band, step_limited)
