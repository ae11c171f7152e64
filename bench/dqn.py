"""DQN benchmarks: decision latency, training throughput, and SB3's DQN side by side.

    .venv/bin/python bench/dqn.py [--budget-s 120] [--skip-sb3] [--out runs/bench/dqn.json]

1. Decision latency of the shipped bundles for the paper's 4 UAVs: one full decision as the
   controller makes it (encode the observation from positions, greedy act, step), numpy, and the
   ONNX form through onnxruntime. Target ≤ 1 ms median on the CPU (the paper: 210 ms).
2. Training throughput of `uavctl train` (agent-steps/s: one agent-step = one UAV's transition).
3. stable-baselines3's DQN (bench-only extra) on the single-agent round-robin view with the paper's
   settings, for the same wall-clock budget as ours; greedy sum rate on the evaluation walk (mean
   channel) over time for both, and the wall time each needs to reach the `paper` preset's quality
   (the sum rate our run reaches at the end of the budget ×0.97 … see `quality` below).
Both use torch with one thread. Evaluation time is excluded from SB3's clock and included in
ours (conservative for ours).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def latency(bundle_dir: str, n: int = 2000) -> dict[str, float]:
    from uavctl.planners import make_planner, planning_context
    from uavctl.scenario import load_scenario

    sc = load_scenario("scenarios/paper.toml")
    ctx = planning_context(sc)
    planner = make_planner(f"dqn:{bundle_dir}", ctx, sc)
    # consecutive instants over the whole horizon, restarted each horizon: a bundle with a UE
    # forecast applies it only after its history window, so a short cycle would time it without
    horizon = sc.instants
    traj = sc.ue_trajectory(horizon)
    start = planner.bundle.initial_uav_xy_m
    if start is None:  # a fleet-agnostic bundle records no start: the scenario's t = 0 optimum
        from uavctl.train.reference import initial_positions

        start = initial_positions(sc)
    times = []
    uav = start
    for k in range(n):
        t = k % horizon
        if t == 0:
            planner.reset(start)
            uav = start
        t0 = time.perf_counter()
        uav = planner.plan(traj[t], uav, t)
        times.append(time.perf_counter() - t0)
    out = {
        "decision_ms_median": 1e3 * float(np.median(times)),
        "decision_ms_p99": 1e3 * float(np.percentile(times, 99)),
    }
    onnx_path = Path(bundle_dir) / "policy.onnx"
    if onnx_path.is_file():
        from uavctl.policy.onnx_export import OnnxPolicy

        pol = OnnxPolicy(onnx_path)
        obs = planner.observation(uav, traj[0], 0)
        ts = []
        for _ in range(n):
            t0 = time.perf_counter()
            pol.act(obs)
            ts.append(time.perf_counter() - t0)
        out["onnx_act_ms_median"] = 1e3 * float(np.median(ts))
        ts = []
        for _ in range(n):
            t0 = time.perf_counter()
            planner.bundle.act(obs)
            ts.append(time.perf_counter() - t0)
        out["numpy_act_ms_median"] = 1e3 * float(np.median(ts))
    return out


def ours(budget_s: float, out_dir: str) -> dict:
    """Train the paper preset until the budget; eval curve (wall s, sum rate) from its CSV."""
    from uavctl.train.dqn import make_args, read_scalars, train

    args = make_args(
        "paper",
        seed=1,
        episodes=100000,
        n_envs=8,
        eval_every_episodes=8,
        progress=False,
        out_dir=out_dir,
        run_name="bench_ours",
        checkpoint_every_episodes=0,
    )
    # a bounded episode count for about the budget, from one timed probe batch
    probe = make_args(
        "paper",
        seed=1,
        episodes=8,
        n_envs=8,
        eval_every_episodes=0,
        progress=False,
        out_dir=out_dir,
        run_name="bench_probe",
        checkpoint_every_episodes=0,
    )
    t0 = time.perf_counter()
    r = train(probe)
    per_batch_s = time.perf_counter() - t0
    args.episodes = max(8, int(budget_s / per_batch_s) * 8)
    t0 = time.perf_counter()
    result = train(args)
    wall = time.perf_counter() - t0
    scal = read_scalars(result.run_dir / "scalars.csv")
    walls = {}
    import csv

    with (result.run_dir / "scalars.csv").open() as f:
        for row in csv.DictReader(f):
            if row["name"] == "charts/eval_sum_rate_bps":
                walls[int(row["episode"])] = float(row["wall_s"])
    curve = [(walls[e], v) for e, v in scal["charts/eval_sum_rate_bps"]]
    return {
        "wall_s": wall,
        "agent_steps": result.agent_steps,
        "agent_steps_per_s": result.agent_steps / wall,
        "episodes": result.episodes,
        "curve": curve,
        "probe_agent_steps_per_s": r.agent_steps / per_batch_s,
    }


def sb3(budget_s: float, eval_every_steps: int = 10_000) -> dict:
    import torch
    from stable_baselines3 import DQN

    from uavctl.scenario import load_scenario
    from uavctl.train.env import make_round_robin_env
    from uavctl.train.reference import initial_positions

    torch.set_num_threads(1)
    sc = load_scenario("scenarios/paper.toml")
    init = initial_positions(sc)
    env = make_round_robin_env(sc, init)
    eval_env = make_round_robin_env(sc, init)
    model = DQN(
        "MlpPolicy",
        env,
        learning_rate=0.01,
        buffer_size=2000,
        learning_starts=200,
        batch_size=50,
        gamma=0.9,
        train_freq=1,
        gradient_steps=1,
        target_update_interval=200,
        exploration_fraction=0.01,
        exploration_initial_eps=0.1,
        exploration_final_eps=0.1,
        policy_kwargs={"net_arch": [10]},
        seed=1,
        device="cpu",
        verbose=0,
    )

    def evaluate() -> float:
        obs, _ = eval_env.reset(options={"walk_seed": sc.seeds.walk})
        rates, done = [], False
        while not done:
            a, _ = model.predict(obs, deterministic=True)
            obs, _, term, trunc, info = eval_env.step(int(a))
            if "sum_rate_bps" in info:
                rates.append(info["sum_rate_bps"])
            done = term or trunc
        return float(np.mean(rates))

    train_s, steps, curve = 0.0, 0, []
    while train_s < budget_s:
        t0 = time.perf_counter()
        model.learn(eval_every_steps, reset_num_timesteps=False)
        train_s += time.perf_counter() - t0
        steps += eval_every_steps
        curve.append((train_s, evaluate()))
    return {
        "wall_s": train_s,
        "agent_steps": steps,
        "agent_steps_per_s": steps / train_s,
        "curve": curve,
    }


def time_to(curve: list[tuple[float, float]], quality: float) -> float | None:
    return next((w for w, v in curve if v >= quality), None)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--budget-s", type=float, default=120.0)
    p.add_argument("--skip-sb3", action="store_true")
    p.add_argument("--out", default="runs/bench/dqn.json")
    ns = p.parse_args()
    import torch

    torch.set_num_threads(1)
    report: dict = {"latency": {}}
    for b in sorted(str(p.parent) for p in Path("policies").glob("*/policy.json")):
        if (Path(b) / "policy.json").is_file():
            report["latency"][b] = latency(b)
            print(b, report["latency"][b], flush=True)
    report["ours"] = ours(ns.budget_s, str(Path(ns.out).parent))
    print("ours", {k: v for k, v in report["ours"].items() if k != "curve"}, flush=True)
    # quality = the paper preset's: the best greedy eval our run reaches within the budget, ×0.97
    quality = 0.97 * max(v for _, v in report["ours"]["curve"])
    report["quality_bps"] = quality
    report["ours"]["time_to_quality_s"] = time_to(report["ours"]["curve"], quality)
    if not ns.skip_sb3:
        try:
            report["sb3"] = sb3(report["ours"]["wall_s"])
        except ImportError as exc:
            report["sb3"] = {"error": f"stable-baselines3 not installed: {exc}"}
        else:
            report["sb3"]["time_to_quality_s"] = time_to(report["sb3"]["curve"], quality)
            report["sb3"]["best_bps"] = max(v for _, v in report["sb3"]["curve"])
            t_o, t_s = report["ours"]["time_to_quality_s"], report["sb3"]["time_to_quality_s"]
            report["speedup_to_quality"] = (
                t_s / t_o
                if t_o and t_s
                else f"> {report['sb3']['wall_s'] / (t_o or 1):.1f}"
                " (SB3 did not reach it within the budget)"
            )
            report["throughput_ratio"] = (
                report["ours"]["agent_steps_per_s"] / report["sb3"]["agent_steps_per_s"]
            )
        print("sb3", {k: v for k, v in report["sb3"].items() if k != "curve"}, flush=True)
    Path(ns.out).parent.mkdir(parents=True, exist_ok=True)
    Path(ns.out).write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps({k: v for k, v in report.items() if k not in ("ours", "sb3")}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
