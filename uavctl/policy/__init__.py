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

__all__ = [
    "KNOWN_ENCODINGS",
    "BundleError",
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
