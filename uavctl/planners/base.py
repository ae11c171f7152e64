"""The planner interface: a UE snapshot and the current UAV positions in, new UAV positions out."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from uavctl.netmodel.network import Network

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PlanningContext:
    """What every planner may know about the scenario (nothing that changes per instant)."""

    network: Network
    area_width_m: float
    area_height_m: float
    n_uavs: int
    step_m: float  # how far a UAV moves in one instant
    instants: int
    grid_size: int  # G: candidates are the centres of a G×G grid over the area

    def grid_candidates_xy_m(self, grid_size: int | None = None) -> FloatArray:
        """(G², 2) centres of a G×G grid over the area, row-major from (0, 0)."""
        g = self.grid_size if grid_size is None else grid_size
        xs = (np.arange(g) + 0.5) * (self.area_width_m / g)
        ys = (np.arange(g) + 0.5) * (self.area_height_m / g)
        gx, gy = np.meshgrid(xs, ys, indexing="xy")
        return np.stack([gx.ravel(), gy.ravel()], axis=-1)

    def clamp_to_area(self, xy_m: FloatArray) -> FloatArray:
        return np.clip(xy_m, [0.0, 0.0], [self.area_width_m, self.area_height_m])


class Planner(ABC):
    """Decides where the UAVs go at each instant. Planners decide on the mean channel (h = 1)."""

    name: str = "planner"

    def __init__(self, context: PlanningContext) -> None:
        self.context = context

    def reset(self, initial_uav_xy_m: FloatArray) -> None:  # noqa: B027 - optional hook
        """Start of a horizon; the UAVs are at `initial_uav_xy_m`."""

    @abstractmethod
    def plan(self, ue_xy_m: FloatArray, uav_xy_m: FloatArray, instant: int) -> FloatArray:
        """(U, 2) UE positions and (M, 2) current UAV positions → (M, 2) new UAV positions."""
