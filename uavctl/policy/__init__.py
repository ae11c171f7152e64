"""Runtime side of the DQN policies: bundles, observation encoders, greedy `act()`.

Never imports `uavctl.train` (or torch): a controller on a companion computer needs only numpy,
safetensors and, for the ONNX form, onnxruntime.

    bundle = load_bundle("policies/paper-dqn", n_uavs=4)
    obs = encode_observation(bundle.observation, uav_xy_m, ue_xy_m, instant)   # (M, obs_dim)
    actions = bundle.act(obs)                                                  # (M,)
    # a motion-aware encoding (`ego` v2) also reads the UEs of a few instants ago:
    # history.push(instant, ue_xy_m); past, lag = history.past(instant)
    # obs = encode_observation(bundle.observation, uav_xy_m, ue_xy_m, instant, past, lag)
    targets_xy_m = uav_xy_m + bundle.moves[actions] * bundle.step_m

`act()` is stateless. A bundle with a UE forecast, a motion history or a route prior (the
shipped default has all three) keeps state over a run; it acts as it was measured through
`BundleObserver`, the `dqn` planner's own path:

    observer = BundleObserver.for_scenario(bundle, scenario)
    actions = observer.act(uav_xy_m, ue_xy_m, instant)                          # each instant
"""

from uavctl.policy.bundle import (
    BundleError,
    NetworkSpec,
    PolicyBundle,
    action_table,
    load_bundle,
    save_bundle,
)
from uavctl.policy.observation import (
    KNOWN_ENCODINGS,
    ObservationError,
    ObservationSpec,
    UEHistory,
    encode_batch,
    encode_observation,
)
from uavctl.policy.observer import BundleObserver

__all__ = [
    "KNOWN_ENCODINGS",
    "BundleError",
    "BundleObserver",
    "NetworkSpec",
    "ObservationError",
    "ObservationSpec",
    "PolicyBundle",
    "UEHistory",
    "action_table",
    "encode_batch",
    "encode_observation",
    "load_bundle",
    "save_bundle",
]
