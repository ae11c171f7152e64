"""`uavctl sweep`: grid / random search over training settings × scenarios × seeds on Ray Tune.

A sweep config (TOML, see `sweeps/example.toml`):

    name = "lr-x-net"
    preset = "dqn-grid"                 # base preset of every trial (`uavctl train --preset`)
    scenarios = ["small"]               # shipped names, or files (from here or the config's folder)
    seeds = [1, 2]                      # training seeds
    search = "grid"                     # grid: cartesian product of [grid]; random: [random]
    samples = 4                         # random only: settings drawn
    random_seed = 0                     # random only
    [train]                             # fixed overrides of every trial (any `Args` field)
    episodes = 32
    [grid]                              # field → list of values
    learning_rate = [1e-3, 3e-3]
    [random]                            # field → {loguniform|uniform = [lo, hi]} | {choice = [...]}
    learning_rate = { loguniform = [1e-4, 1e-2] }
    [eval]                              # evaluation of each trial's bundle (`uavctl eval` protocol)
    instants = 60                       # 0: the scenario's T
    seeds = [101]                       # walk/fading seeds (unseen by training)
    planners = ["fixed", "kmeans"]      # references evaluated beside the bundle
    [schedule]                          # early stopping (Ray Tune's ASHA)
    early_stopping = "asha"             # or "none": every trial trains to the end
    rungs = 4                           # training is cut into this many equal parts (reports)
    grace_rungs = 1                     # no trial is stopped before this many
    reduction_factor = 2                # ASHA keeps the best 1/factor at each rung

Each trial (setting, scenario, seed) is one Ray Tune trial (1 CPU) of `ray.tune.Tuner`, with
Tune's variant generator as the search algorithm over the drawn settings and ASHA as the
scheduler: the trial trains rung by rung (each rung resumes the last one's checkpoint, which is
bit-identical to one straight run), reporting the greedy sum rate on the scenario's evaluation
walk after each; ASHA stops the weak ones. A trial that reaches the end exports a normal policy
bundle (`trials/<id>/bundle`) and runs `uavctl eval` on it (`trials/<id>/eval_summary.json`); a
stopped one records where it stopped (`trials/<id>/stopped.json`). Tune's experiment state lives
in `tune/`; `--resume` continues it with `Tuner.restore` (and a trial whose bundle and summary
exist is never rerun). At the end: `results.csv` (per trial), `table.md` and `table.csv` (per
setting × scenario, mean ± std over the seeds that finished), `sum_rate.png`, and the best
setting's best bundle copied to `best_bundle/`.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import shutil
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uavctl.io import atomic_write_json, atomic_write_text
from uavctl.plotting import plot_sweep

BUNDLE = "bundle"
EVAL_SUMMARY = "eval_summary.json"
STOPPED = "stopped.json"  # a trial that ASHA stopped: at which rung, after how many episodes


class SweepError(ValueError):
    pass


@dataclass
class SweepConfig:
    name: str
    preset: str
    scenarios: list[str]
    seeds: list[int]
    search: str = "grid"
    samples: int = 4
    random_seed: int = 0
    train: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, list[Any]] = field(default_factory=dict)
    random: dict[str, dict[str, Any]] = field(default_factory=dict)
    eval_instants: int = 0
    eval_seeds: list[int] = field(default_factory=lambda: [101])
    eval_planners: list[str] = field(default_factory=lambda: ["fixed", "kmeans"])
    early_stopping: str = "asha"  # asha | none
    rungs: int = 4
    grace_rungs: int = 1
    reduction_factor: float = 2.0


@dataclass(frozen=True)
class Trial:
    setting_id: str
    setting: dict[str, Any]  # the swept fields only
    scenario: str
    seed: int

    @property
    def trial_id(self) -> str:
        return f"{self.setting_id}__{Path(self.scenario).stem}__s{self.seed}"


def _scenario_path(name: str, config_dir: Path) -> str:
    """A scenario of a sweep config: a path from the working folder, else from the config's own
    folder, else a shipped name (`small`, `paper`), which `load_scenario` resolves."""
    # absolute: Tune's workers run in their own folders
    if Path(name).is_absolute() or Path(name).exists():
        return str(Path(name).resolve())
    beside = config_dir / name
    return str(beside.resolve()) if beside.exists() else name


def load_config(path: str | Path) -> SweepConfig:
    from uavctl.train.dqn import PRESETS, Args

    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise SweepError(f"{path}: {exc}") from None
    known = {
        "name", "preset", "scenarios", "seeds", "search", "samples", "random_seed",
        "train", "grid", "random", "eval", "schedule",
    }  # fmt: skip
    unknown = set(data) - known
    if unknown:
        raise SweepError(f"{path}: unknown keys {sorted(unknown)}; known: {sorted(known)}")
    ev = data.get("eval", {})
    sched = data.get("schedule", {})
    unknown_sched = set(sched) - {"early_stopping", "rungs", "grace_rungs", "reduction_factor"}
    if unknown_sched:
        raise SweepError(f"{path}: [schedule] unknown keys {sorted(unknown_sched)}")
    cfg = SweepConfig(
        name=str(data.get("name", Path(path).stem)),
        preset=str(data.get("preset", "paper")),
        scenarios=[_scenario_path(str(s), Path(path).parent) for s in data.get("scenarios", [])],
        seeds=[int(s) for s in data.get("seeds", [1])],
        search=str(data.get("search", "grid")),
        samples=int(data.get("samples", 4)),
        random_seed=int(data.get("random_seed", 0)),
        train=dict(data.get("train", {})),
        grid={k: list(v) for k, v in data.get("grid", {}).items()},
        random=dict(data.get("random", {})),
        eval_instants=int(ev.get("instants", 0)),
        eval_seeds=[int(s) for s in ev.get("seeds", [101])],
        eval_planners=[str(p) for p in ev.get("planners", ["fixed", "kmeans"])],
        early_stopping=str(sched.get("early_stopping", "asha")),
        rungs=int(sched.get("rungs", 4)),
        grace_rungs=int(sched.get("grace_rungs", 1)),
        reduction_factor=float(sched.get("reduction_factor", 2.0)),
    )
    if cfg.early_stopping not in ("asha", "none"):
        raise SweepError(
            f"{path}: [schedule] early_stopping = {cfg.early_stopping!r}: must be asha or none"
        )
    if cfg.rungs < 1 or cfg.grace_rungs < 1 or cfg.reduction_factor <= 1:
        raise SweepError(
            f"{path}: [schedule] rungs and grace_rungs must be ≥ 1 and reduction_factor > 1"
        )
    if cfg.preset not in PRESETS:
        raise SweepError(f"{path}: unknown preset {cfg.preset!r}; known: {', '.join(PRESETS)}")
    if not cfg.scenarios:
        raise SweepError(f"{path}: `scenarios` is empty")
    if cfg.search not in ("grid", "random"):
        raise SweepError(f"{path}: search must be grid or random, got {cfg.search!r}")
    fields = set(Args.__dataclass_fields__)
    reserved = {"scenario", "seed", "out_dir", "run_name", "resume", "progress", "preset"}
    for key in [*cfg.train, *cfg.grid, *cfg.random]:
        if key not in fields or key in reserved:
            raise SweepError(f"{path}: {key!r} is not a sweepable training setting")
    return cfg


def _sample(spec: dict[str, Any], rng: np.random.Generator, key: str) -> Any:
    if "choice" in spec:
        options = list(spec["choice"])
        return options[int(rng.integers(len(options)))]
    if "uniform" in spec:
        lo, hi = spec["uniform"]
        return float(rng.uniform(lo, hi))
    if "loguniform" in spec:
        lo, hi = spec["loguniform"]
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    if "randint" in spec:
        lo, hi = spec["randint"]
        return int(rng.integers(lo, hi + 1))
    raise SweepError(f"[random] {key}: give one of choice, uniform, loguniform, randint")


def settings(cfg: SweepConfig) -> list[dict[str, Any]]:
    """The swept settings: the grid's cartesian product, or `samples` random draws."""
    if cfg.search == "grid":
        keys = sorted(cfg.grid)
        return [
            dict(zip(keys, vals, strict=True))
            for vals in itertools.product(*(cfg.grid[k] for k in keys))
        ]
    rng = np.random.default_rng(cfg.random_seed)
    return [
        {k: _sample(cfg.random[k], rng, k) for k in sorted(cfg.random)} for _ in range(cfg.samples)
    ]


def setting_id(setting: dict[str, Any]) -> str:
    """Readable and stable: `learning_rate=0.001,hidden_sizes=64-64` shortened + hash."""
    parts = []
    for k in sorted(setting):
        v = setting[k]
        text = (
            "-".join(map(str, v))
            if isinstance(v, list | tuple)
            else f"{v:.3g}"
            if isinstance(v, float)
            else str(v)
        )
        parts.append(f"{k}={text}")
    digest = hashlib.sha1(json.dumps(setting, sort_keys=True).encode()).hexdigest()[:6]
    return (",".join(parts)[:60] or "base") + f"~{digest}"


def trials(cfg: SweepConfig) -> list[Trial]:
    out = []
    for s in settings(cfg):
        sid = setting_id(s)
        for scenario in cfg.scenarios:
            for seed in cfg.seeds:
                out.append(Trial(sid, s, scenario, seed))
    return out


def trial_stopped(out_dir: Path, trial: Trial) -> bool:
    """Stopped early by ASHA (and not finished since)."""
    d = out_dir / "trials" / trial.trial_id
    return (d / STOPPED).is_file() and not (d / EVAL_SUMMARY).is_file()


def trial_done(out_dir: Path, trial: Trial) -> bool:
    d = out_dir / "trials" / trial.trial_id
    return (d / BUNDLE / "policy.json").is_file() and (d / EVAL_SUMMARY).is_file()


METRIC = "score_bps"  # greedy sum rate on the scenario's evaluation walk (mean channel)
TUNE_DIR = "tune"


def rung_targets(episodes: int, n_envs: int, rungs: int) -> list[int]:
    """Episode counts at which a trial reports: `rungs` near-equal parts of whole batches."""
    batches = max(1, -(-episodes // n_envs))
    rungs = max(1, min(rungs, batches))
    return [round(batches * r / rungs) * n_envs for r in range(1, rungs)] + [episodes]


def trial_args(cfg: SweepConfig, trial: Trial, tdir: Path, **changes: Any) -> Any:
    from uavctl.train.dqn import make_args

    return make_args(
        cfg.preset,
        **{
            **cfg.train,
            **trial.setting,
            "scenario": trial.scenario,
            "seed": trial.seed,
            "out_dir": str(tdir),
            "run_name": "train",
            "progress": False,
            "command": ["uavctl", "sweep", cfg.name, trial.trial_id],
            **changes,
        },
    )


def train_in_rungs(
    cfg: SweepConfig, trial: Trial, tdir: Path, report: Any = None
) -> tuple[Any, float]:
    """Train a trial rung by rung (resume = one straight run); `report(rung, episodes, result)`
    after each. Returns the last TrainResult and the training wall time."""
    from uavctl.train.dqn import train

    start = time.perf_counter()
    base = trial_args(cfg, trial, tdir)
    rungs = cfg.rungs if cfg.early_stopping == "asha" else 1
    targets = rung_targets(base.episodes, base.n_envs, rungs)
    shutil.rmtree(tdir / "train", ignore_errors=True)  # a trial restarted by Tune starts afresh
    result = None
    for rung, target in enumerate(targets, start=1):
        if result is None:
            args = trial_args(cfg, trial, tdir, episodes=target)
        else:
            # a resume takes the checkpoint's settings and exactly the flags its command gives
            # (`uavctl.train.dqn.resumed_args`): the rung's command line, written out
            from uavctl.train.dqn import make_args

            ckpt = str(result.checkpoint)
            args = make_args(
                cfg.preset, resume=ckpt, episodes=target, progress=False,
                command=["uavctl", "train", "--resume", ckpt, "--episodes", str(target),
                         "--no-progress"],
            )  # fmt: skip
        result = train(args)
        if report is not None and rung < len(targets):
            report(rung, target, result)
    assert result is not None
    return result, time.perf_counter() - start


def evaluate_trial(cfg: SweepConfig, trial: Trial, tdir: Path, result: Any, train_s: float,
                   start: float) -> dict[str, Any]:  # fmt: skip
    """Export the trial's bundle and evaluate it (the `uavctl eval` protocol)."""
    from uavctl.evaluation import run_evaluation, summary_dict
    from uavctl.scenario import load_scenario
    from uavctl.train.export import export_checkpoint

    # export into a temporary name, then rename: a bundle dir that exists is complete
    tmp = tdir / f".{BUNDLE}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    export_checkpoint(result.checkpoint, tmp, export_command=["uavctl", "sweep", cfg.name])
    shutil.rmtree(tdir / BUNDLE, ignore_errors=True)
    tmp.rename(tdir / BUNDLE)
    scenario = load_scenario(trial.scenario)
    label = "dqn:bundle"
    per_seed: list[dict[str, Any]] = []
    for ev_seed in cfg.eval_seeds:
        specs = [f"dqn:{tdir / BUNDLE}", *cfg.eval_planners]
        ev = run_evaluation(scenario, specs, cfg.eval_instants or None, ev_seed, progress=False)
        per_seed.append(summary_dict(ev))
    record = {
        "trial_id": trial.trial_id,
        "setting_id": trial.setting_id,
        "setting": trial.setting,
        "scenario": trial.scenario,
        "seed": trial.seed,
        "eval_seeds": cfg.eval_seeds,
        "train_wall_s": train_s,
        "eval_wall_s": time.perf_counter() - start - train_s,
        "training_eval_sum_rate_bps": result.final_eval_sum_rate_bps,
        "sum_rate_bps": float(
            np.mean([s["planners"][label]["mean_sum_rate_bps"] for s in per_seed])
        ),
        "references_bps": {
            p: float(np.mean([s["planners"][p]["mean_sum_rate_bps"] for s in per_seed]))
            for p in cfg.eval_planners
        },
        "eval": per_seed,
    }
    atomic_write_json(tdir / EVAL_SUMMARY, record)
    return record


def run_trial(cfg: SweepConfig, trial: Trial, out_dir: str, report: Any = None) -> dict[str, Any]:
    """Train (rung by rung) → bundle → eval for one trial; returns the eval record."""
    tdir = Path(out_dir) / "trials" / trial.trial_id
    tdir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    result, train_s = train_in_rungs(cfg, trial, tdir, report)
    return evaluate_trial(cfg, trial, tdir, result, train_s, start)


def _tune_trainable(config: dict[str, Any]) -> None:
    """One Ray Tune trial: reports the training score per rung; ASHA may stop it between rungs."""
    from ray import tune

    cfg = SweepConfig(**config["sweep"])
    trial = all_trials_by_id(cfg)[config["trial_id"]]
    out = Path(config["out_dir"])
    tdir = out / "trials" / trial.trial_id
    if trial_done(out, trial):  # finished before (a resumed sweep): report it, never retrain
        rec = json.loads((tdir / EVAL_SUMMARY).read_text())
        tune.report({METRIC: rec["training_eval_sum_rate_bps"], "done_before": True,
                     "sum_rate_bps": rec["sum_rate_bps"], "episodes": -1})  # fmt: skip
        return

    def report(rung: int, episodes: int, result: Any) -> None:
        tune.report({METRIC: result.final_eval_sum_rate_bps, "episodes": episodes, "rung": rung})

    rec = run_trial(cfg, trial, str(out), report)
    tune.report({METRIC: rec["training_eval_sum_rate_bps"], "sum_rate_bps": rec["sum_rate_bps"],
                 "episodes": trial_args(cfg, trial, tdir).episodes})  # fmt: skip


def all_trials_by_id(cfg: SweepConfig) -> dict[str, Trial]:
    return {t.trial_id: t for t in trials(cfg)}


def _tuner(cfg: SweepConfig, out: Path, todo: list[Trial], num_cpus: int | None) -> Any:
    from ray import tune
    from ray.tune.schedulers import ASHAScheduler, FIFOScheduler
    from ray.tune.search import BasicVariantGenerator

    def n_parts(t: Trial) -> int:
        a = trial_args(cfg, t, out)
        return len(rung_targets(a.episodes, a.n_envs, cfg.rungs))

    n_rungs = max(n_parts(t) for t in todo)
    if cfg.early_stopping == "asha" and n_rungs > 1:
        scheduler: Any = ASHAScheduler(
            time_attr="training_iteration",
            max_t=n_rungs + 1,  # the rungs' reports, then the final one
            grace_period=min(cfg.grace_rungs, n_rungs),
            reduction_factor=cfg.reduction_factor,
        )
    else:
        scheduler = FIFOScheduler()
    sweep_dict = {**cfg.__dict__}
    param_space = {
        "trial_id": tune.grid_search([t.trial_id for t in todo]),
        "sweep": sweep_dict,
        "out_dir": str(out.resolve()),
    }
    return tune.Tuner(
        tune.with_resources(_tune_trainable, {"cpu": 1}),
        param_space=param_space,
        tune_config=tune.TuneConfig(
            metric=METRIC,
            mode="max",
            search_alg=BasicVariantGenerator(max_concurrent=num_cpus or 0),
            scheduler=scheduler,
            trial_dirname_creator=lambda t: str(t.config["trial_id"])[:100],
        ),
        run_config=tune.RunConfig(
            name=TUNE_DIR,
            storage_path=str(out.resolve()),
            verbose=0,
            failure_config=tune.FailureConfig(max_failures=0),
        ),
    )


def run_sweep(
    cfg: SweepConfig,
    out_dir: str | Path,
    address: str | None = None,
    num_cpus: int | None = 2,
    log: Any = print,
    resume: bool = False,
) -> dict[str, Any]:
    """Run (or resume) every trial on Ray Tune, then write the table, plot and best bundle."""
    from uavctl.distributed import init_ray, require_ray

    require_ray()
    try:
        from ray import tune
    except ImportError as exc:
        raise SweepError(f"sweeps need Ray Tune: pip install 'uavctl[ray]' ({exc})") from None
    out = Path(out_dir)
    (out / "trials").mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "sweep.json", {**cfg.__dict__})
    all_trials = trials(cfg)
    todo = [t for t in all_trials if not trial_done(out, t)]
    log(f"sweep {cfg.name}: {len(all_trials)} trials, {len(all_trials) - len(todo)} done, "
        f"{len(todo)} to run")  # fmt: skip
    if todo:
        init_ray(address, num_cpus=None if address else num_cpus)
        state = out / TUNE_DIR
        results: list[Any] = []
        if resume and tune.Tuner.can_restore(str(state.resolve())):
            log(f"sweep {cfg.name}: restoring Ray Tune's experiment from {state}")
            tuner = tune.Tuner.restore(
                str(state.resolve()),
                trainable=tune.with_resources(_tune_trainable, {"cpu": 1}),
                resume_unfinished=True,
                resume_errored=True,
            )
            results += list(tuner.fit())
        # what Tune did not finish (a fresh sweep, or trials its saved state did not hold)
        remaining = [t for t in todo if not trial_done(out, t) and not trial_stopped(out, t)]
        if remaining:
            shutil.rmtree(state, ignore_errors=True)
            tuner = _tuner(cfg, out, remaining, None if address else num_cpus)
            results += list(tuner.fit())
        failures = []
        for r in results:
            tid = r.config.get("trial_id")
            metrics = r.metrics or {}
            if r.error is not None:
                failures.append((tid, repr(r.error)))
                log(f"  {tid}: FAILED {r.error!r}")
            elif "sum_rate_bps" in metrics:
                log(f"  {tid}: {metrics['sum_rate_bps'] / 1e6:.2f} Mbit/s")
            elif tid is not None:  # no final report and no error: ASHA stopped it
                atomic_write_json(out / "trials" / str(tid) / STOPPED, {
                    "trial_id": tid, "rung": metrics.get("rung"),
                    "episodes": metrics.get("episodes"), METRIC: metrics.get(METRIC),
                })  # fmt: skip
                log(f"  {tid}: stopped early by ASHA after {metrics.get('episodes')} episodes")
        if failures:
            atomic_write_json(out / "failures.json", failures)
    return summarise(cfg, out, all_trials)


def summarise(cfg: SweepConfig, out: Path, all_trials: list[Trial]) -> dict[str, Any]:
    records = []
    stopped = []
    for t in all_trials:
        p = out / "trials" / t.trial_id / EVAL_SUMMARY
        if p.is_file():
            records.append(json.loads(p.read_text()))
        elif (out / "trials" / t.trial_id / STOPPED).is_file():
            stopped.append(json.loads((out / "trials" / t.trial_id / STOPPED).read_text()))
    # per trial
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    refs = list(cfg.eval_planners)
    w.writerow(["trial_id", "setting_id", "scenario", "seed", "sum_rate_bps",
                *[f"{r}_bps" for r in refs], "train_wall_s"])  # fmt: skip
    for r in records:
        w.writerow([r["trial_id"], r["setting_id"], r["scenario"], r["seed"],
                    f"{r['sum_rate_bps']:.3f}", *[f"{r['references_bps'][x]:.3f}" for x in refs],
                    f"{r['train_wall_s']:.1f}"])  # fmt: skip
    atomic_write_text(out / "results.csv", buf.getvalue())
    # per setting × scenario
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in records:
        groups.setdefault((r["setting_id"], r["scenario"]), []).append(r)
    rows = []
    for (sid, scen), rs in groups.items():
        vals = np.array([r["sum_rate_bps"] for r in rs])
        rows.append({
            "setting_id": sid, "scenario": scen, "trials": len(rs),
            "mean_bps": float(vals.mean()), "std_bps": float(vals.std()),
            **{f"{x}_bps": float(np.mean([r["references_bps"][x] for r in rs])) for x in refs},
        })  # fmt: skip
    rows.sort(key=lambda r: (r["scenario"], -r["mean_bps"]))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    head = ["setting_id", "scenario", "trials", "mean_bps", "std_bps", *[f"{x}_bps" for x in refs]]
    w.writerow(head)
    for r in rows:
        w.writerow([r[h] if isinstance(r[h], str | int) else f"{r[h]:.3f}" for h in head])
    atomic_write_text(out / "table.csv", buf.getvalue())
    md = [
        f"# Sweep `{cfg.name}` — preset {cfg.preset}, seeds {cfg.seeds}, eval seeds "
        f"{cfg.eval_seeds}",
        "",
        "Sum rate of each setting's bundles with the scenario's fading (`uavctl eval` "
        "protocol), mean ± std over training seeds (Mbit/s).",
        "",
        "| setting | scenario | trials | sum rate | " + " | ".join(refs) + " |",
        "|---|---|---:|---:|" + "---:|" * len(refs),
    ]
    for r in rows:
        md.append(
            f"| `{r['setting_id']}` | {Path(r['scenario']).stem} | {r['trials']} | "
            f"{r['mean_bps'] / 1e6:.2f} ± {r['std_bps'] / 1e6:.2f} | "
            + " | ".join(f"{r[f'{x}_bps'] / 1e6:.2f}" for x in refs)
            + " |"
        )
    best: dict[str, Any] = {}
    if rows:
        # best setting by the mean over all its trials (every scenario), then its best trial
        by_setting: dict[str, list[float]] = {}
        for r in records:
            by_setting.setdefault(r["setting_id"], []).append(r["sum_rate_bps"])
        best_sid = max(by_setting, key=lambda s: float(np.mean(by_setting[s])))
        best_rec = max((r for r in records if r["setting_id"] == best_sid),
                       key=lambda r: r["sum_rate_bps"])  # fmt: skip
        src = out / "trials" / best_rec["trial_id"] / BUNDLE
        tmp = out / ".best_bundle.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(src, tmp)
        shutil.rmtree(out / "best_bundle", ignore_errors=True)
        tmp.rename(out / "best_bundle")
        best = {
            "setting_id": best_sid,
            "trial_id": best_rec["trial_id"],
            "sum_rate_bps": best_rec["sum_rate_bps"],
            "bundle": str(out / "best_bundle"),
        }
        md += [
            "",
            f"Best setting: `{best_sid}`; best bundle (trial `{best_rec['trial_id']}`, "
            f"{best_rec['sum_rate_bps'] / 1e6:.2f} Mbit/s) copied to `best_bundle/`.",
        ]
        atomic_write_json(out / "best.json", best)
    atomic_write_text(out / "table.md", "\n".join(md) + "\n")
    plot_sweep(rows, refs, out / "sum_rate.png", cfg.name)
    if stopped:
        atomic_write_json(out / "stopped.json", stopped)
    return {
        "trials": len(all_trials),
        "completed": len(records),
        "stopped": len(stopped),
        "rows": rows,
        "best": best,
    }
