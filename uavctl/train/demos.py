"""Demonstrations from the route oracle, for DQfD-style training (`Args.demo_*`).

The route oracle (`uavctl.planners.route_oracle`) knows a walk's whole future and solves every
UAV's route on the step lattice by exact DP; a causal policy cannot fly it, but it can learn
from it what to do *before* the crowd moves (leave a dispersing hot spot early, meet a gathering
crowd half-way): the anticipation that a γ = 0.9 TD target only sees ~10 instants ahead.

- `demo_walks`: the training walks the oracle is solved on — the scenario's own walks (seeds
  drawn from the run seed, far from the evaluation seeds < 10⁶ and from the training episodes'
  seeds) and crowd-motion variants of the *train* split (never the held-out split, never the
  validation variants `train_variants`..).
- `oracle_routes`: the solved routes (T, M, 2) per walk, cached by content (`solve_cached`), so
  `python -m uavctl.train.demos` can solve them ahead, in parallel, and `train` only reads them.
- `demo_transitions`: the routes replayed through `BatchedMovementEnv` as action indices, giving
  (s, a, r, s') with the run's own observation encoding and reward.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uavctl.netmodel.mobility import MOVES

FloatArray = NDArray[np.float64]
# demo walk seeds: disjoint from evaluation (< 10⁶) and from `training_walk_seed` (its own salt)
_DEMO_SALT = 0xDE30


@dataclass(frozen=True)
class DemoWalk:
    """One walk the oracle is solved on: a scenario spec (name/path or `variant:N`) and a seed."""

    scenario: str
    walk_seed: int

    @property
    def label(self) -> str:
        return f"{self.scenario}@{self.walk_seed}"


def demo_walk_seed(run_seed: int, k: int) -> int:
    return int(np.random.SeedSequence([run_seed, k, _DEMO_SALT]).generate_state(1)[0]) + 1_000_000


def demo_walks(scenario: str, run_seed: int, own_walks: int, variants: int) -> list[DemoWalk]:
    """`own_walks` walks of the scenario, then one walk of each of the first `variants` members
    of the train split of `uavctl.variants`."""
    from uavctl.variants import split

    out = [DemoWalk(scenario, demo_walk_seed(run_seed, k)) for k in range(own_walks)]
    for k, index in enumerate(split("train", variants)):
        out.append(DemoWalk(f"variant:{index}", demo_walk_seed(run_seed, 100_000 + k)))
    return out


def _load(spec: str) -> Any:
    if spec.startswith("variant:"):
        from uavctl.variants import variant

        return variant(int(spec.split(":", 1)[1]))
    from uavctl.scenario import load_scenario

    return load_scenario(spec)


def walk_trajectory(walk: DemoWalk, instants: int) -> FloatArray:
    return np.asarray(_load(walk.scenario).ue_trajectory(instants, walk.walk_seed), np.float64)


def oracle_route(
    walk: DemoWalk,
    initial_xy_m: FloatArray,
    instants: int,
    passes: int,
    cache_dir: str | Path | None,
    progress: bool = False,
) -> FloatArray:
    """The oracle's route (T, M, 2) for one walk from `initial_xy_m` (cached by content)."""
    from uavctl.planners import planning_context
    from uavctl.planners.route_oracle import oracle_for, solve_cached

    scenario = _load(walk.scenario)
    ctx = planning_context(scenario)
    oracle = oracle_for(ctx, passes, progress=progress)  # the `route-oracle` planner's
    traj = scenario.ue_trajectory(instants, walk.walk_seed)
    return solve_cached(oracle, [traj], initial_xy_m, cache_dir).route_xy_m


def teacher_route(
    walk: DemoWalk,
    initial_xy_m: FloatArray,
    instants: int,
    teacher: str,
    cache_dir: str | Path | None,
) -> FloatArray:
    """The route (T, M, 2) a causal planner `teacher` flies on one walk from `initial_xy_m`
    (cached by content: teacher spec and code version, scenario, walk, start)."""
    import hashlib

    from uavctl.planners import make_planner, planning_context

    scenario = _load(walk.scenario)
    h = hashlib.sha256(
        f"teacher-route-v1;{teacher};{scenario.content_hash};{walk.walk_seed};{instants};".encode()
    )
    h.update(np.ascontiguousarray(initial_xy_m, dtype=np.float64).tobytes())
    path = None if cache_dir is None else Path(cache_dir) / f"teacher_{h.hexdigest()[:24]}.npy"
    if path is not None and path.is_file():
        return np.load(path)
    context = planning_context(scenario)
    planner = make_planner(teacher, context, scenario)
    if getattr(planner, "uses_future_walk", False):
        raise ValueError(f"demo_teacher = {teacher!r}: reads the future walk; use route-oracle")
    traj = scenario.ue_trajectory(instants, walk.walk_seed)
    uav = np.array(initial_xy_m, dtype=np.float64)[:, :2]
    planner.reset(uav)
    route = np.empty((instants, *uav.shape))
    for t in range(instants):
        uav = np.asarray(planner.plan(traj[t], uav, t), dtype=np.float64)
        route[t] = uav
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npy")
        np.save(tmp, route)
        tmp.replace(path)  # atomic: a reader never sees half a route
    return route


def _solve_one(job: tuple[DemoWalk, FloatArray, int, int, str | None]) -> tuple[str, float]:
    walk, initial, instants, passes, cache = job
    t0 = time.perf_counter()
    oracle_route(walk, initial, instants, passes, cache)
    return walk.label, time.perf_counter() - t0


def oracle_routes(
    walks: Sequence[DemoWalk],
    initial_xy_m: FloatArray,
    instants: int,
    passes: int,
    cache_dir: str | Path | None,
    jobs: int = 1,
    progress: bool = True,
) -> list[FloatArray]:
    """Routes for every walk; with `jobs` > 1 the uncached ones are solved in parallel first."""
    cache = None if cache_dir is None else str(cache_dir)
    if jobs > 1 and cache is not None:
        todo = [(w, initial_xy_m, instants, passes, cache) for w in walks]
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for i, (label, secs) in enumerate(pool.map(_solve_one, todo), 1):
                if progress:
                    print(f"demos: {i}/{len(todo)} {label} ({secs:.0f} s)", file=sys.stderr,
                          flush=True)  # fmt: skip
    routes = []
    for i, w in enumerate(walks, 1):
        t0 = time.perf_counter()
        routes.append(oracle_route(w, initial_xy_m, instants, passes, cache_dir))
        if progress and jobs <= 1:
            secs = time.perf_counter() - t0
            print(f"demos: {i}/{len(walks)} {w.label} ({secs:.0f} s)", file=sys.stderr, flush=True)
    return routes


POTENTIAL_VERSION = 1


def oracle_potential(
    walk: DemoWalk,
    initial_xy_m: FloatArray,
    instants: int,
    passes: int,
    cache_dir: str | Path | None,
) -> tuple[list[NDArray[np.float32]], FloatArray]:
    """Per UAV j, Φ_j (T + 1, ny, nx): the route oracle's value to go of UAV j at each lattice
    cell before instant t's move (the others on the oracle's routes), minus its value at the
    oracle's own cell, in units of the oracle's mean sum rate (instants' worth of the whole
    fleet's rate); and the lattices' origins (M, 2). Cached beside the route."""
    import hashlib

    from uavctl.planners import planning_context
    from uavctl.planners.route_oracle import RouteOracle

    route = oracle_route(walk, initial_xy_m, instants, passes, cache_dir)
    initial = np.asarray(initial_xy_m, dtype=np.float64)[:, :2]
    h = hashlib.sha256()
    for part in (route, initial, np.array([instants, passes, POTENTIAL_VERSION], np.float64)):
        h.update(np.ascontiguousarray(part, dtype=np.float64).tobytes())
    scenario = _load(walk.scenario)  # by content: a name and its file give the same key
    h.update(f"{scenario.content_hash}@{walk.walk_seed}".encode())
    path = None if cache_dir is None else Path(cache_dir) / f"potential_{h.hexdigest()[:24]}.npz"
    if path is not None and path.is_file():
        with np.load(path) as doc:
            m = int(doc["n_uavs"])
            return [doc[f"phi_{j}"] for j in range(m)], doc["origin_m"]
    ctx = planning_context(scenario)
    oracle = RouteOracle(ctx.network, ctx.area_width_m, ctx.area_height_m, ctx.step_m,
                         max_passes=passes)  # fmt: skip
    traj = scenario.ue_trajectory(instants, walk.walk_seed)
    before = np.concatenate([initial[None], route[:-1]], axis=0)  # (T, M, 2) before each move
    phis, origins = [], []
    for j in range(len(initial)):
        lat, to_go = oracle.value_to_go([traj], route, initial, j)
        k0, i0 = divmod(lat.index_of(initial[j]), lat.nx)
        mean_rate = to_go[0, k0, i0] / instants
        cells = np.rint((before[:, j] - [lat.x0_m, lat.y0_m]) / lat.step_m).astype(np.int64)
        base = np.append(to_go[np.arange(instants), cells[:, 1], cells[:, 0]], 0.0)
        phi = (to_go - base[:, None, None]) / mean_rate
        floor = np.nanmin(np.where(np.isfinite(phi), phi, np.nan), axis=(1, 2))
        phi = np.where(np.isfinite(phi), phi, floor[:, None, None])  # unreachable: the worst
        phis.append(phi.astype(np.float32))
        origins.append([lat.x0_m, lat.y0_m])
    origin = np.asarray(origins)
    if path is not None:
        tmp = path.with_suffix(".tmp.npz")
        tables = {f"phi_{j}": x for j, x in enumerate(phis)}
        np.savez(tmp, n_uavs=len(phis), origin_m=origin, **tables)
        tmp.replace(path)
    return phis, origin


def _potential_one(job: tuple[DemoWalk, FloatArray, int, int, str | None]) -> tuple[str, float]:
    walk, initial, instants, passes, cache = job
    t0 = time.perf_counter()
    oracle_potential(walk, initial, instants, passes, cache)
    return walk.label, time.perf_counter() - t0


def load_potential(
    args: Any, initial_xy_m: FloatArray, instants: int, step_m: float,
    cache_dir: str | Path | None = None, progress: bool = True,
) -> tuple[Any, FloatArray]:  # fmt: skip
    """The shaping potential of a run (`Args.shaping_scale` > 0) over its demonstration walks
    → (`uavctl.train.env.Potential`, their UE trajectories (K, T, U, 2))."""
    from uavctl.planners.reference_trace import DEFAULT_CACHE_DIR
    from uavctl.train.env import Potential

    cache = DEFAULT_CACHE_DIR if cache_dir is None else cache_dir
    walks = demo_walks(args.scenario, args.seed, args.demo_walks, args.demo_variants)
    if not walks:
        raise ValueError("shaping_scale > 0 needs demonstration walks (demo_walks/demo_variants)")
    per_walk = []
    for i, w in enumerate(walks, 1):
        t0 = time.perf_counter()
        per_walk.append(oracle_potential(w, initial_xy_m, instants, args.demo_passes, cache))
        if progress:
            secs = time.perf_counter() - t0
            print(f"potential: {i}/{len(walks)} {w.label} ({secs:.0f} s)", file=sys.stderr,
                  flush=True)  # fmt: skip
    m = len(per_walk[0][0])
    values = [float(args.shaping_scale) * np.stack([pw[0][j] for pw in per_walk]) for j in range(m)]
    # γ_s = 1: F is the move's change of the hindsight value to go, so a move that pays only
    # beyond the γ = 0.9 horizon (leaving a dispersing crowd early) is worth it now; this is
    # guidance that changes the objective (not the policy-invariant γ_s = γ form)
    potential = Potential(values, per_walk[0][1], step_m, gamma=1.0)
    trajectories = np.stack([walk_trajectory(w, instants) for w in walks])
    return potential, trajectories


def route_actions(initial_xy_m: FloatArray, route_xy_m: FloatArray, step_m: float) -> np.ndarray:
    """(T, M) action indices (`uavctl.netmodel.mobility.MOVES`) that fly a lattice route.

    Raises if a move is not one of the five (the oracle never moves more than one step)."""
    path = np.concatenate([np.asarray(initial_xy_m)[None, :, :2], route_xy_m[:, :, :2]], axis=0)
    delta = np.diff(path, axis=0) / step_m  # (T, M, 2)
    dist = np.linalg.norm(delta[:, :, None, :] - MOVES[None, None], axis=-1)  # (T, M, 5)
    actions = dist.argmin(-1)
    worst = float(dist.min(-1).max(initial=0.0))
    if worst > 1e-6:
        raise ValueError(f"route is not on the {step_m} m step lattice (off by {worst:.3g} steps)")
    return actions


def demo_transitions(
    env: Any, trajectories: FloatArray, actions: np.ndarray, n_step: int = 1, gamma: float = 0.9
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Fly (E, T, M) actions on (E, T, U, 2) walks in `env` (E = env.n_envs) → per-agent
    n-step transitions obs (M, K, D), actions (M, K), returns (M, K), next obs (M, K, D),
    K = E·(T − n + 1): the same transitions as the episodes' own (`NStepWindow`)."""
    from uavctl.train.td import NStepWindow

    window = NStepWindow(n_step, gamma)
    obs = env.set_trajectories(trajectories)
    s: list[Any] = []
    a: list[Any] = []
    r: list[Any] = []
    s2: list[Any] = []
    for t in range(actions.shape[1]):
        next_obs, rewards, _, done = env.step(actions[:, t])
        full = window.push(obs.transpose(1, 0, 2), actions[:, t].T, rewards.T,
                           next_obs.transpose(1, 0, 2))  # fmt: skip
        if full is not None:
            for out, x in zip((s, a, r, s2), full, strict=True):
                out.append(x)
        obs = next_obs
        if done:
            break
    return (
        np.concatenate(s, axis=1).astype(np.float32),
        np.concatenate(a, axis=1),
        np.concatenate(r, axis=1).astype(np.float32),
        np.concatenate(s2, axis=1).astype(np.float32),
    )


def load_demonstrations(
    args: Any, scenario: Any, obs_spec: Any, initial_xy_m: FloatArray, instants: int,
    cache_dir: str | Path | None = None, progress: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """The demonstration transitions a run with `args` (`uavctl.train.dqn.Args`) learns from."""
    from uavctl.planners.reference_trace import DEFAULT_CACHE_DIR
    from uavctl.train.env import BatchedMovementEnv

    if args.validation_variants > 0 and args.demo_variants > args.train_variants:
        raise ValueError(
            f"demo_variants = {args.demo_variants} > train_variants = {args.train_variants}: the "
            "demonstrations would include the validation variants"
        )
    walks = demo_walks(args.scenario, args.seed, args.demo_walks, args.demo_variants)
    cache = DEFAULT_CACHE_DIR if cache_dir is None else cache_dir
    teacher = getattr(args, "demo_teacher", "route-oracle")
    if teacher == "route-oracle":
        routes = oracle_routes(
            walks, initial_xy_m, instants, args.demo_passes, cache, progress=progress
        )
    else:
        routes = []
        for i, w in enumerate(walks, 1):
            t0 = time.perf_counter()
            routes.append(teacher_route(w, initial_xy_m, instants, teacher, cache))
            if progress:
                secs = time.perf_counter() - t0
                print(f"demos ({teacher}): {i}/{len(walks)} {w.label} ({secs:.0f} s)",
                      file=sys.stderr, flush=True)  # fmt: skip
    trajectories = np.stack([walk_trajectory(w, instants) for w in walks])
    actions = np.stack([route_actions(initial_xy_m, r, scenario.uav_step_m) for r in routes])
    env = BatchedMovementEnv(
        scenario, len(walks), obs_spec, initial_xy_m, instants, reward=args.reward
    )
    return demo_transitions(env, trajectories, actions, args.n_step, args.gamma)


def main(argv: list[str] | None = None) -> int:
    """Solve (and cache) the oracle demonstrations a training run with these settings reads."""
    from uavctl.planners.reference_trace import DEFAULT_CACHE_DIR
    from uavctl.scenario import load_scenario
    from uavctl.train.reference import initial_positions

    p = argparse.ArgumentParser(prog="python -m uavctl.train.demos", description=main.__doc__)
    p.add_argument("--scenario", default="paper", help="scenario (default: paper)")
    p.add_argument("--seed", type=int, default=1, help="training run seed (default: 1)")
    p.add_argument("--demo-walks", type=int, default=16, help="own walks (default: 16)")
    p.add_argument("--demo-variants", type=int, default=16, help="train variants (default: 16)")
    p.add_argument("--demo-passes", type=int, default=1, help="oracle passes (default: 1)")
    p.add_argument("--instants", type=int, default=0, help="0: the scenario's T (default: 0)")
    p.add_argument("--jobs", type=int, default=1, help="parallel solver processes (default: 1)")
    p.add_argument("--cache-dir", default=str(DEFAULT_CACHE_DIR), help="solution cache folder")
    p.add_argument("--potentials", action="store_true",
                   help="also the shaping potentials (value to go) of every walk")  # fmt: skip
    a = p.parse_args(argv)
    scenario = load_scenario(a.scenario)
    instants = a.instants or scenario.instants
    walks = demo_walks(a.scenario, a.seed, a.demo_walks, a.demo_variants)
    t0 = time.perf_counter()
    initial = initial_positions(scenario)
    oracle_routes(walks, initial, instants, a.demo_passes, a.cache_dir, jobs=a.jobs)
    if a.potentials:
        todo = [(w, initial, instants, a.demo_passes, a.cache_dir) for w in walks]
        with ProcessPoolExecutor(max_workers=max(1, a.jobs)) as pool:
            for i, (label, secs) in enumerate(pool.map(_potential_one, todo), 1):
                print(f"potential: {i}/{len(todo)} {label} ({secs:.0f} s)", file=sys.stderr,
                      flush=True)  # fmt: skip
    print(f"{len(walks)} demonstration routes in {a.cache_dir} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
