"""Training throughput of this checkout against another one, side by side in one run.

    PYTHONPATH=$PWD .venv/bin/python bench/train_speed.py --other /tmp/main-worktree [--rounds 3]

Each round trains the `paper` preset as `bench/dqn.py` does (8 envs, greedy evaluation every
8 episodes, torch one thread) once in this checkout and once in the other, alternating, each in
its own process (imports and one warm-up batch outside the clock), and prints agent-steps/s of
both, per round and as medians, and their ratio. Alternating rounds share the machine's load, so
the ratio holds on a busy machine where the absolute figures do not. With `--fingerprint` it also
checks that both trained the same weights (sha256 of the final checkpoint's q_net).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import hashlib, json, sys, tempfile, time
import torch
torch.set_num_threads(1)
from uavctl.train.dqn import make_args, train
episodes = int(sys.argv[1])
with tempfile.TemporaryDirectory() as d:
    common = dict(seed=1, n_envs=8, eval_every_episodes=8, progress=False, out_dir=d,
                  checkpoint_every_episodes=0)
    train(make_args("paper", episodes=8, run_name="warm", **common))  # imports, caches
    t0 = time.perf_counter()
    r = train(make_args("paper", episodes=episodes, run_name="timed", **common))
    wall = time.perf_counter() - t0
    ck = torch.load(r.checkpoint, map_location="cpu", weights_only=False)
    h = hashlib.sha256()
    for k, v in sorted(ck["q_net"].items()):
        h.update(k.encode()); h.update(v.numpy().tobytes())
    print(json.dumps({"agent_steps_per_s": r.agent_steps / wall, "wall_s": wall,
                      "q_net_sha256": h.hexdigest()[:16]}))
"""


def run_one(checkout: Path, episodes: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(checkout))
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(episodes)],
        cwd=checkout, env=env, capture_output=True, text=True, check=False,
    )  # fmt: skip
    if out.returncode != 0:
        raise SystemExit(f"training in {checkout} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--other", required=True, help="the other checkout (e.g. a worktree of main)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--episodes", type=int, default=24, help="timed episodes, a multiple of 8")
    p.add_argument("--fingerprint", action="store_true", help="require identical q_net weights")
    ns = p.parse_args()
    here, other = Path(__file__).resolve().parents[1], Path(ns.other).resolve()
    if not (other / "uavctl").is_dir():
        raise SystemExit(f"--other {other}: no uavctl package there")
    ours_s, theirs_s, hashes = [], [], set()
    for k in range(ns.rounds):
        a = run_one(here, ns.episodes)
        b = run_one(other, ns.episodes)
        ours_s.append(a["agent_steps_per_s"])
        theirs_s.append(b["agent_steps_per_s"])
        hashes |= {("this", a["q_net_sha256"]), ("other", b["q_net_sha256"])}
        print(f"round {k + 1}: this {a['agent_steps_per_s']:.0f} agent-steps/s, "
              f"other {b['agent_steps_per_s']:.0f}", flush=True)  # fmt: skip
    med_a, med_b = statistics.median(ours_s), statistics.median(theirs_s)
    same = len({h for _, h in hashes}) == 1
    print(json.dumps({
        "this_agent_steps_per_s_median": med_a,
        "other_agent_steps_per_s_median": med_b,
        "ratio_this_over_other": med_a / med_b,
        "same_q_net_weights": same,
    }, indent=1))  # fmt: skip
    if ns.fingerprint and not same:
        print(f"the two checkouts trained different weights: {sorted(hashes)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
