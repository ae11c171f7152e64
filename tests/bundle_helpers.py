"""Random-weight policy bundles on the paper scenario, for the bundle tests (merge, guard)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from uavctl.policy import NetworkSpec, ObservationSpec, save_bundle
from uavctl.scenario import load_scenario

SCENARIO = "scenarios/paper.toml"


def random_bundle(
    path: Path,
    seed: int,
    hidden: tuple[int, ...],
    encoding: tuple[str, int] = ("grid", 1),
    **meta: Any,
) -> Path:
    """A per-agent MLP bundle with N(0, 0.5) weights; `meta` adds or overrides policy.json
    fields (`activation` picks the network's)."""
    scenario = load_scenario(SCENARIO)
    spec = ObservationSpec.for_scenario(*encoding, scenario)
    net = NetworkSpec(scenario.n_uavs, spec.obs_dim, hidden, 5, meta.pop("activation", "relu"))
    rng = np.random.default_rng(seed)
    weights = [
        (
            rng.normal(0, 0.5, (net.n_agents, n_in, n_out)).astype(np.float32),
            rng.normal(0, 0.5, (net.n_agents, n_out)).astype(np.float32),
        )
        for n_in, n_out in net.layer_shapes()
    ]
    base = {
        "step_m": scenario.uav_step_m,
        "scenario": {"name": scenario.name, "content_hash": scenario.content_hash},
        "initial_uav_xy_m": [[1000.0, 1000.0]] * scenario.n_uavs,
        "command": ["uavctl", "train", "--seed", str(seed)],
        "training_progress": {"wall_s": 10.0 * seed},
    }
    return save_bundle(path, net, spec, weights, {**base, **meta})
