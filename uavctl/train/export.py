"""Training checkpoint → policy bundle (`uavctl export`)."""

from __future__ import annotations

import json
import platform
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np

from uavctl.policy.bundle import TRAINING_SCALARS_FILE, NetworkSpec, save_bundle
from uavctl.policy.observation import ObservationSpec

TRAINING_SCALARS_FILE_IN_RUN = "scalars.csv"  # in the training run directory

PACKAGES = ("uavctl", "numpy", "torch", "safetensors", "onnx", "onnxruntime")


def package_versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            out[name] = None
    return out


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    import torch

    ckpt = torch.load(str(path), map_location="cpu", weights_only=True)
    if not isinstance(ckpt, dict) or ckpt.get("format") != "uavctl-dqn-checkpoint-1":
        raise ValueError(f"{path}: not a uavctl DQN training checkpoint")
    return ckpt


def checkpoint_weights(
    ckpt: dict[str, Any], which: str = "best"
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per-layer (w, b) of the checkpoint's nets: `best` = the weights with the best validation
    sum rate when the run validated (else the last), `last` = the last weights."""
    state = ckpt["best_q_net"] if which == "best" and "best_q_net" in ckpt else ckpt["q_net"]
    n_layers = sum(1 for k in state if k.startswith("w"))
    return [
        (
            state[f"w{i}"].numpy().astype(np.float32),
            state[f"b{i}"].numpy().astype(np.float32),
        )
        for i in range(n_layers)
    ]


def export_checkpoint(
    checkpoint: str | Path,
    out_dir: str | Path,
    write_onnx: bool = False,
    results: dict[str, Any] | None = None,
    export_command: list[str] | None = None,
    which: str = "best",
) -> Path:
    """Write `out_dir` as a bundle from a checkpoint; `results` go into policy.json as is.

    `which`: `best` exports the weights that scored best on the run's validation walks (when it
    validated; otherwise the last weights), `last` the last weights.
    """
    ckpt = load_checkpoint(checkpoint)
    args = json.loads(ckpt["args_json"])
    obs = ObservationSpec.from_json(json.loads(ckpt["observation_json"]))
    weights = checkpoint_weights(ckpt, which)
    if which == "best" and "best_q_net" in ckpt:
        selected = {
            "weights": "best on validation",
            "episode": int(ckpt["best_episode"]),
            "validation_seeds": [int(v) for v in ckpt["validation_seeds"].tolist()],
            "val_sum_rate_bps_mean_channel": float(ckpt["best_val_sum_rate_bps"]),
        }
    else:
        selected = {"weights": "last", "episode": int(ckpt["episode"])}
    network = NetworkSpec(
        n_agents=obs.n_uavs,
        obs_dim=obs.obs_dim,
        hidden_sizes=tuple(int(h) for h in args["hidden_sizes"]),
        n_actions=int(weights[-1][0].shape[-1]),
        activation=str(args["activation"]),
    )
    meta: dict[str, Any] = {
        "preset": args["preset"],
        "step_m": float(ckpt["step_m"]),
        "scenario": {
            "name": ckpt["scenario_name"],
            "content_hash": ckpt["scenario_hash"],
            "path": args["scenario"],
        },
        "initial_uav_xy_m": ckpt["initial_uav_xy_m"].numpy().tolist(),
        "training": args,
        "training_progress": {
            "episodes": int(ckpt["episode"]),
            "agent_steps": int(ckpt["agent_steps"]),
            "gradient_steps": int(ckpt["update_step"]),
            "wall_s": float(ckpt["wall_s"]),
            "eval_sum_rate_bps_mean_channel": float(ckpt["last_eval_sum_rate_bps"]),
            "exported": selected,
        },
        "results": results or {},
        "command": args.get("command") or [],
        "export_command": export_command or [],
        "packages": package_versions(),
    }
    # the training curve travels with the bundle (the paper's Fig. 4 from a shipped policy)
    scalars_csv = Path(checkpoint).parent / TRAINING_SCALARS_FILE_IN_RUN
    extra = {TRAINING_SCALARS_FILE: scalars_csv.read_bytes()} if scalars_csv.exists() else None
    return save_bundle(
        out_dir, network, obs, weights, meta, write_onnx=write_onnx, extra_files=extra
    )
