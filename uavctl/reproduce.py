"""`uavctl reproduce`: the paper's results (Fig. 3, 4, 5, Table I) from the shipped policies.

One folder, one `report.md` that embeds the figures and puts our numbers beside the paper's and
the machine they were measured on. The evaluation itself is `uavctl eval`'s (`run_evaluation` +
`write_outputs`, one folder per seed under `eval/`); this module only chooses what to run,
warms up the JIT kernels so that Table I measures decisions rather than compilation, averages
over seeds and writes the figures and the report. `--train` retrains both presets first.
"""

from __future__ import annotations

import csv
import datetime as dt
import json
import os
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uavctl import __version__, plotting
from uavctl.evaluation import (
    PAPER_PROCESSING_MS,
    EvaluationResult,
    run_evaluation,
    summary_dict,
    write_outputs,
)
from uavctl.io import atomic_write_json, atomic_write_text
from uavctl.planners import planner_label
from uavctl.policy.bundle import TRAINING_SCALARS_FILE
from uavctl.resources import resolve_policy, resolve_scenario
from uavctl.revision import NOT_A_CHECKOUT, git_revision
from uavctl.scenario import Scenario, load_scenario

DEFAULT_SCENARIO = "paper"  # shipped scenarios and bundles by name (uavctl.resources)
DEFAULT_BUNDLES = ("paper-dqn", "dqn-grid")  # the paper's preset, then ours
BASELINES = ("exhaustive", "kmeans", "fixed")
PAPER_MACHINE = "Intel Core i5-4430 (4 cores, 3.0 GHz), averaged over 10 runs"
PAPER_INSTANTS = 500
PAPER_EPISODES = 50_000
FIG3 = "fig3_association.png"
FIG4 = "fig4_training_curve.png"
FIG5 = "fig5_sum_rate.png"
TABLE1_MD = "table1.md"
TABLE1_CSV = "table1.csv"
RESULTS_JSON = "results.json"
REPORT_MD = "report.md"


@dataclass
class ReproduceConfig:
    out_dir: Path
    scenario: Path = Path(DEFAULT_SCENARIO)
    instants: int | None = None
    seeds: Sequence[int] | None = None  # None: the scenario's own walk + fading seeds
    bundles: Sequence[str] = DEFAULT_BUNDLES
    train: bool = False
    train_episodes: int | None = None  # None: each shipped bundle's episode count
    progress: bool = True
    command: list[str] = field(default_factory=list)


@dataclass
class Reproduction:
    out_dir: Path
    report: Path
    results: dict[str, Any]
    figures: dict[str, Path]


def _say(text: str) -> None:
    print(f"uavctl reproduce: {text}", file=sys.stderr, flush=True)


def machine_info() -> dict[str, Any]:
    """Platform, CPU model (from /proc/cpuinfo where there is one), cores."""
    cpu_model = platform.processor() or None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu_model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = os.cpu_count()
    info: dict[str, Any] = {
        "platform": platform.platform(),
        "cpu_model": cpu_model,
        "cpu_count": os.cpu_count(),
        "usable_cores": usable,
        "python": platform.python_version(),
    }
    try:
        import numba

        info["numba"] = numba.__version__
    except ImportError:
        info["numba"] = None  # the exhaustive planner falls back to numpy: slower
    try:
        load = os.getloadavg()
        info["load_average_1m"] = round(load[0], 2)
    except (AttributeError, OSError):
        pass
    return info


def revision_text(summary: dict[str, Any]) -> str:
    """`uavctl 0.1.0 at git revision `abc1234`` or `uavctl 0.1.0 (not a git checkout)`."""
    version = f"uavctl {summary.get('uavctl_version', __version__)}"
    rev = summary.get("git_revision")
    return f"{version} at git revision `{rev}`" if rev else f"{version} ({NOT_A_CHECKOUT})"


def training_scalars(bundle: str | Path) -> Path | None:
    """The training curve of a bundle: shipped beside it, else the run directory it came from."""
    root = Path(bundle)
    shipped = root / TRAINING_SCALARS_FILE
    if shipped.exists():
        return shipped
    try:
        training = json.loads((root / "policy.json").read_text()).get("training", {})
    except (OSError, json.JSONDecodeError):
        return None
    run_name = training.get("run_name")
    if not run_name:
        return None
    candidate = Path(training.get("out_dir", "runs")) / run_name / "scalars.csv"
    return candidate if candidate.exists() else None


def _bundle_meta(bundle: str | Path) -> dict[str, Any]:
    return json.loads((Path(bundle) / "policy.json").read_text())


def claim_lines(summary: dict[str, Any]) -> list[str]:
    """Which of the evaluated policies reproduce the paper's claim (the DQN beats K-means and
    follows the exhaustive closely), from the measured sum rates of this very run."""
    per_seed = summary.get("per_seed") or []
    if not per_seed:
        return []

    def mean(label: str) -> float | None:
        values = [p[label]["mean_sum_rate_bps"] for p in per_seed if label in p]
        return float(np.mean(values)) if len(values) == len(per_seed) else None

    kmeans, exhaustive = mean("kmeans"), mean("exhaustive")
    if kmeans is None:
        return []
    lines = ["- The paper's claim (its DQN beats K-means and follows the exhaustive closely), "
             "measured here over the walks above:"]  # fmt: skip
    for b, v in summary["bundles"].items():
        label = planner_label(f"dqn:{b}")
        rate = mean(label)
        if rate is None:
            continue
        versus = f"{rate / kmeans:.3f} of K-means"
        if exhaustive:
            versus += f", {rate / exhaustive:.3f} of the exhaustive"
        verdict = "beats K-means: reproduces it" if rate > kmeans else "below K-means: does not"
        lines.append(f"  - `{b}` (preset `{v['preset']}`): {versus} — {verdict}.")
    return lines


def _resolve_if_present(bundle: str) -> str:
    try:
        return str(resolve_policy(bundle))
    except ValueError:  # --train makes it: a preset name (train_bundles), never a guess
        return str(bundle)


def train_bundles(config: ReproduceConfig) -> list[tuple[str, Path]]:
    """Retrain both presets from scratch into OUT/train and export them to OUT/policies."""
    import dataclasses
    from dataclasses import asdict

    from uavctl.policy import BundleError
    from uavctl.train.dqn import PRESETS, args_from_json, make_args, train
    from uavctl.train.export import export_checkpoint

    out: list[tuple[str, Path]] = []
    for bundle in config.bundles:
        policy_json = Path(bundle) / "policy.json"
        if not policy_json.is_file():
            if str(bundle) not in PRESETS:
                raise BundleError(
                    f"{bundle}: no policy.json and not a preset ({', '.join(PRESETS)}), "
                    "nothing to retrain"
                )
            meta, training = {}, asdict(make_args(str(bundle)))  # a preset named explicitly
        else:
            meta = _bundle_meta(bundle)
            training = meta.get("training")
        if not isinstance(training, dict):
            # no guessing from the bundle's path: only its own record says how it was trained
            raise BundleError(
                f"{policy_json}: no `training` record (the settings it was trained with), "
                "so --train cannot retrain it"
            )
        episodes = config.train_episodes or int(
            meta.get("training_progress", {}).get("episodes", training.get("episodes", 256))
        )
        name = Path(bundle).name
        # the bundle's own settings (preset, encoder and its parameters, reward, γ, n-step, …)
        args = dataclasses.replace(
            args_from_json(training),
            scenario=str(config.scenario),
            episodes=episodes,
            out_dir=str(config.out_dir / "train"),
            run_name=name,
            progress=config.progress,
            resume="",
            command=["uavctl", "reproduce", "--train"],
            resume_commands=[],
        )
        _say(
            f"training {name} (preset {args.preset}, {args.encoding} v{args.encoding_version}) "
            f"for {episodes} episodes → {config.out_dir / 'train'}"
        )
        result = train(args)
        bundle_dir = export_checkpoint(
            result.checkpoint,
            config.out_dir / "policies" / name,
            export_command=["uavctl", "reproduce", "--train"],
        )
        out.append((str(bundle_dir), Path(result.run_dir) / "scalars.csv"))
    return out


def warm_up(scenario: Scenario, specs: Sequence[str]) -> None:
    """One untimed decision per method: numba compiles its kernels on the first call."""
    from uavctl.evaluation import run_planner
    from uavctl.planners import initial_uav_positions, planning_context

    trajectory = scenario.ue_trajectory(1)
    context = planning_context(scenario)
    initial = initial_uav_positions(context, trajectory[0])
    for spec in specs:
        run_planner(spec, scenario, context, trajectory, initial, scenario.seeds.fading)


def reproduce(config: ReproduceConfig) -> Reproduction:
    started = time.monotonic()
    out = Path(config.out_dir)
    scenario = load_scenario(config.scenario)
    config.scenario = resolve_scenario(config.scenario)  # a shipped name → its file
    n_t = config.instants or scenario.instants
    if n_t < 1:
        raise ValueError(f"--instants must be ≥ 1, got {n_t}")
    # shipped bundles by name (`paper-dqn`) or folders; checked before any work or output
    config.bundles = [_resolve_if_present(b) for b in config.bundles]
    if not config.train:
        for b in config.bundles:
            if not (Path(b) / "policy.json").exists():
                raise FileNotFoundError(
                    f"{b}/policy.json: no policy bundle there (pass --train to train one)"
                )
    out.mkdir(parents=True, exist_ok=True)

    if config.train:
        trained = train_bundles(config)
        bundles = [b for b, _ in trained]
        scalars = {b: s for b, s in trained}
    else:
        bundles = list(config.bundles)
        scalars = {b: training_scalars(b) for b in bundles}
    specs = [f"dqn:{b}" for b in bundles] + list(BASELINES)
    seeds: list[int | None] = list(config.seeds) if config.seeds else [None]
    steps = 2 + len(seeds)
    _say(f"[1/{steps}] warming up {', '.join(planner_label(s) for s in specs)} (JIT, untimed)")
    warm_up(scenario, specs)

    results: list[EvaluationResult] = []
    for k, seed in enumerate(seeds):
        label = "scenario seeds" if seed is None else f"seed {seed}"
        _say(f"[{k + 2}/{steps}] {label}: {len(specs)} methods × {n_t} instants")
        result = run_evaluation(scenario, specs, n_t, seed, progress=config.progress)
        write_outputs(result, out / "eval" / _seed_dir(seed, scenario))
        results.append(result)

    _say(f"[{steps}/{steps}] figures, Table I, report")
    figures = {
        "fig3": out / FIG3,
        "fig4": out / FIG4,
        "fig5": out / FIG5,
    }
    plotting.plot_snapshot(results[0], figures["fig3"])
    plot_training_curves([(b, scalars.get(b)) for b in bundles], figures["fig4"])
    plot_sum_rate_mean(results, figures["fig5"])
    machine = machine_info()
    table = table_rows(results)
    summary: dict[str, Any] = {
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "command": config.command,
        "uavctl_version": __version__,
        "git_revision": git_revision(),  # None outside a checkout (an installed wheel)
        "scenario": scenario.name,
        "scenario_path": str(config.scenario),
        "scenario_hash": scenario.content_hash,
        "instants": n_t,
        "scenario_instants": scenario.instants,
        "seeds": [{"walk_seed": r.walk_seed, "fading_seed": r.fading_seed} for r in results],
        "machine": machine,
        "bundles": {
            b: {
                "preset": _bundle_meta(b).get("preset"),
                "episodes": _bundle_meta(b).get("training_progress", {}).get("episodes"),
                "training_scalars": None if scalars.get(b) is None else str(scalars[b]),
            }
            for b in bundles
        },
        "trained_here": config.train,
        "table1": table,
        "per_seed": [summary_dict(r)["planners"] for r in results],
        "wall_s": None,
    }
    write_table(table, out / TABLE1_MD, out / TABLE1_CSV)
    summary["wall_s"] = round(time.monotonic() - started, 1)
    atomic_write_json(out / RESULTS_JSON, summary)
    report = out / REPORT_MD
    atomic_write_text(report, report_markdown(summary, figures, out))
    _say(f"done in {summary['wall_s']:.0f} s: {report}")
    return Reproduction(out, report, summary, figures)


def _seed_dir(seed: int | None, scenario: Scenario) -> str:
    return f"seed_{scenario.seeds.walk if seed is None else seed}"


def table_rows(results: Sequence[EvaluationResult]) -> list[dict[str, Any]]:
    """Table I: per method, decision time and sum rate averaged over the seeds."""
    labels = [t.label for t in results[0].traces]
    means = {
        lab: float(np.mean([r.traces[i].mean_sum_rate_bps for r in results]))
        for i, lab in enumerate(labels)
    }
    reference = means.get("exhaustive")
    rows = []
    for i, label in enumerate(labels):
        decision_s = np.concatenate([r.traces[i].decision_s for r in results])
        rows.append(
            {
                "method": label,
                "decision_ms_mean": float(np.mean(decision_s) * 1e3),
                "decision_ms_median": float(np.median(decision_s) * 1e3),
                "decision_ms_max": float(np.max(decision_s) * 1e3),
                "paper_ms": PAPER_PROCESSING_MS.get(label.split(":")[0]),
                "mean_sum_rate_bps": means[label],
                "ratio_to_exhaustive": None if not reference else means[label] / reference,
            }
        )
    return rows


def write_table(rows: Sequence[dict[str, Any]], md_path: Path, csv_path: Path) -> None:
    atomic_write_text(md_path, table_markdown(rows))
    import io

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(csv_path, buf.getvalue())


def table_markdown(rows: Sequence[dict[str, Any]]) -> str:
    lines = [
        "| method | ours: decision mean (ms) | median (ms) | max (ms) | paper (ms) "
        "| mean sum rate (Mbit/s) | ratio to exhaustive |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        paper = r["paper_ms"]
        ratio = r["ratio_to_exhaustive"]
        lines.append(
            f"| {r['method']} | {r['decision_ms_mean']:.3f} | {r['decision_ms_median']:.3f} | "
            f"{r['decision_ms_max']:.3f} | {'' if paper is None else f'{paper:g}'} | "
            f"{r['mean_sum_rate_bps'] / 1e6:.1f} | {'' if ratio is None else f'{ratio:.4f}'} |"
        )
    return "\n".join(lines) + "\n"


def plot_training_curves(sources: Sequence[tuple[str, Path | None]], path: Path) -> None:
    """Fig. 4: one panel per bundle, from its training scalars CSV (None: not found)."""
    from uavctl.train.dqn import read_scalars

    plotting.plot_training_curves(
        [(Path(b).name, None if csv is None else read_scalars(csv)) for b, csv in sources],
        path,
        "Fig. 4 — training curves (paper: 50 000 episodes)",
    )


def plot_sum_rate_mean(results: Sequence[EvaluationResult], path: Path) -> None:
    """Fig. 5: sum rate vs instant per method, averaged over the seeds."""
    seeds = "scenario seeds" if len(results) == 1 else f"mean of {len(results)} seeds"
    plotting.plot_sum_rate(
        [
            (trace.label, np.mean([r.traces[i].sum_rate_bps for r in results], axis=0))
            for i, trace in enumerate(results[0].traces)
        ],
        path,
        f"Fig. 5 — sum rate per method, {results[0].scenario.name} ({seeds})",
    )


def report_markdown(summary: dict[str, Any], figures: dict[str, Path], out: Path) -> str:
    m = summary["machine"]
    n_t, t_full = summary["instants"], summary["scenario_instants"]
    horizon = f"{n_t} instants" + (
        "" if n_t == t_full else f" (**shortened**: the scenario's T is {t_full})"
    )
    seeds = ", ".join(
        f"walk {s['walk_seed']} / fading {s['fading_seed']}" for s in summary["seeds"]
    )
    rel = {k: os.path.relpath(p, out) for k, p in figures.items()}
    lines = [
        f"# Reproduction of Zhong et al., scenario `{summary['scenario']}`",
        "",
        f"Generated {summary['created']} by `{' '.join(summary['command']) or 'uavctl reproduce'}`"
        f" with {revision_text(summary)} in {summary['wall_s']:.0f} s.",
        "",
        f"- Horizon: {horizon}; the paper uses T = {PAPER_INSTANTS}.",
        f"- Seeds: {seeds} ({len(summary['seeds'])} run(s); the paper averages 10).",
        f"- Scenario: `{summary['scenario_path']}` (content hash "
        f"`{summary['scenario_hash'][:16]}`).",
        f"- Machine: {m['cpu_model']} — {m['usable_cores']} usable of {m['cpu_count']} cores, "
        f"{m['platform']}, Python {m['python']}, numba {m['numba'] or 'absent (numpy fallback)'}"
        + (
            f", 1-min load average {m['load_average_1m']} at the end"
            if "load_average_1m" in m
            else ""
        )
        + ".",
        f"- Paper's machine: {PAPER_MACHINE}.",
        "- Policies: "
        + "; ".join(
            f"`{b}` (preset `{v['preset']}`, {v['episodes']} episodes"
            f"{', trained by this command' if summary['trained_here'] else ''})"
            for b, v in summary["bundles"].items()
        )
        + ".",
        *claim_lines(summary),
        "",
        "## Table I — processing time per decision",
        "",
        "Wall time of one `plan()` call (all UAVs), after one untimed warm-up decision per method "
        "(numba compiles on first use); the paper's numbers are from its Table I.",
        "",
        table_markdown(summary["table1"]),
        "## Fig. 5 — sum rate over time",
        "",
        f"![Fig. 5]({rel['fig5']})",
        "",
        "The paper gives Fig. 5 as a plot; this report transcribes no numbers from it. Our "
        "means over the horizon and their ratio to the exhaustive search are in the table "
        "above. Per-seed CSVs, plots and tables: `eval/seed_*/`.",
        "",
        "## Fig. 3 — association snapshot",
        "",
        f"![Fig. 3]({rel['fig3']})",
        "",
        "## Fig. 4 — training curve",
        "",
        f"![Fig. 4]({rel['fig4']})",
        "",
        f"The paper trains {PAPER_EPISODES} episodes. Curves from: "
        + "; ".join(
            f"`{b}` → {('`' + v['training_scalars'] + '`') if v['training_scalars'] else 'none'}"
            for b, v in summary["bundles"].items()
        )
        + ".",
        "",
    ]
    return "\n".join(lines)
