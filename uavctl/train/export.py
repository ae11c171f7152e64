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
from uavctl.train.fleet import EXPORT_FORMATS as FLEET_FORMATS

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
    known = ("uavctl-dqn-checkpoint-1", *FLEET_FORMATS)  # the latter: train.fleet
    if not isinstance(ckpt, dict) or ckpt.get("format") not in known:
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
    if ckpt["format"] in FLEET_FORMATS:  # the deep set shared by any fleet
        if write_onnx:
            raise ValueError(f"{checkpoint}: a deep-set policy has no ONNX form (numpy / torch)")
        from uavctl.train.fleet import export_fleet_checkpoint

        return export_fleet_checkpoint(ckpt, checkpoint, out_dir, export_command, which)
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
            # episodes | max_wall_s (None: a checkpoint from before the end, or an older one)
            "stopped_on": ckpt.get("stopped_on"),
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
    if args.get("max_loss_pct"):  # trained within the filter: it acts within it
        from uavctl.policy.action_filter import GainMargin

        meta["action_filter"] = GainMargin.for_observation(args["max_loss_pct"], obs).to_json()
    # the training curve travels with the bundle (the paper's Fig. 4 from a shipped policy)
    scalars_csv = Path(checkpoint).parent / TRAINING_SCALARS_FILE_IN_RUN
    extra = {TRAINING_SCALARS_FILE: scalars_csv.read_bytes()} if scalars_csv.exists() else None
    return save_bundle(
        out_dir, network, obs, weights, meta, write_onnx=write_onnx, extra_files=extra
    )


# --- verification: a bundle's recorded `results` re-measured ---------------------------------

# timings are not results (they depend on the machine); the rest must reproduce
UNVERIFIED_KEYS = ("decision_ms_median", "decision_ms_mean", "decision_ms_max", "extra_per_seed")
VERIFY_RTOL = 1e-6


class BundleVerificationError(ValueError):
    """A bundle's recorded results do not reproduce (or cannot be re-measured)."""


def _diff(recorded: Any, measured: Any, path: str, rtol: float, out: list[tuple]) -> int:
    """Compare recorded against measured, appending (field, recorded, measured); → #checked."""
    if isinstance(recorded, dict):
        if not isinstance(measured, dict):
            out.append((path, recorded, measured))
            return 1
        n = 0
        for key, value in recorded.items():
            if key in UNVERIFIED_KEYS or key in ("protocol", "command"):
                continue
            if key not in measured:
                out.append((f"{path}.{key}", value, "(not measured by this protocol)"))
                n += 1
                continue
            n += _diff(value, measured[key], f"{path}.{key}", rtol, out)
        return n
    if isinstance(recorded, list):
        if not isinstance(measured, list) or len(recorded) != len(measured):
            out.append((path, recorded, measured))
            return 1
        return sum(
            _diff(r, m, f"{path}[{i}]", rtol, out)
            for i, (r, m) in enumerate(zip(recorded, measured, strict=True))
        )
    if isinstance(recorded, bool) or not isinstance(recorded, int | float):
        if recorded != measured:
            out.append((path, recorded, measured))
        return 1
    if not isinstance(measured, int | float) or not np.isclose(
        float(recorded), float(measured), rtol=rtol, atol=0.0
    ):
        out.append((path, recorded, measured))
    return 1


def _legacy_hash(scenario: Any) -> str | None:
    """The content hash as defined before the typed schema (SHA-256 of the file's raw TOML tree
    in canonical JSON): bundles exported before record that one for the same file."""
    import hashlib
    import tomllib

    if scenario.path is None or not Path(scenario.path).is_file():
        return None
    tree = tomllib.loads(Path(scenario.path).read_text(encoding="utf-8"))
    canonical = json.dumps(tree, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canonical.encode()).hexdigest()


def remeasure_command(bundle_dir: str | Path, results: dict[str, Any]) -> list[str]:
    """The command that re-measures and rewrites a bundle's results with its own protocol."""
    if results.get("command"):
        return [str(c) for c in results["command"]]
    command = ["uavctl", "bundle", "measure", str(bundle_dir)]
    if results.get("seeds"):
        command += ["--seeds", *map(str, results["seeds"])]
    if results.get("instants"):
        command += ["--instants", str(results["instants"])]
    return [*command, "--reference", str(results.get("reference") or "gridsearch")]


def verify_bundle(
    bundle_dir: str | Path,
    rtol: float = VERIFY_RTOL,
    cache_dir: str | Path | None = None,
    use_stored: tuple[str, ...] = ("kmeans",),
    quick: bool = False,
) -> tuple[list[tuple[str, Any, Any]], int]:
    """Re-measure a bundle's `results` → (mismatches (field, recorded, measured), #checked).

    The bundle's own traces (and fixed) are always re-run; the reference's traces come from
    scenarios/references/ or the cache (computed if neither has them); `use_stored` baselines
    from their shipped traces where present (pass () to re-run them too). `quick`: re-run only
    the bundle and fixed, and check every recorded ratio against the recorded sum rates it is
    a ratio of (k-means and the reference are then not re-run; their recorded rates are
    checked against their shipped traces where there are some, `_verify_quick`). Raises
    `BundleVerificationError` when there is nothing to verify or the scenario changed.
    """
    from uavctl.policy.bundle import POLICY_JSON
    from uavctl.scenario import load_scenario
    from uavctl.train.evaluate import measure_results

    bundle_dir = Path(bundle_dir)
    doc = json.loads((bundle_dir / POLICY_JSON).read_text())
    results = doc.get("results") or {}
    if not results:
        raise BundleVerificationError(
            f"{bundle_dir / POLICY_JSON}: results: empty, nothing recorded to verify "
            f"(measure them: uavctl bundle measure {bundle_dir})"
        )
    for key in ("seeds", "instants", "reference"):
        if key not in results:
            raise BundleVerificationError(f"{bundle_dir / POLICY_JSON}: results.{key}: missing")
    scenario = load_scenario(doc["scenario"]["path"])
    recorded_hash = results.get("scenario_hash") or doc["scenario"].get("content_hash")
    if recorded_hash not in (scenario.content_hash, _legacy_hash(scenario)):
        raise BundleVerificationError(
            f"{bundle_dir / POLICY_JSON}: scenario.content_hash: recorded {recorded_hash}, "
            f"{doc['scenario']['path']} now has {scenario.content_hash}"
        )
    if quick:
        return _verify_quick(bundle_dir, results, scenario, rtol)
    measured = measure_results(
        bundle_dir,
        list(results["seeds"]),
        int(results["instants"]),
        str(results["reference"]),
        int(results.get("window", 50)),
        cache_dir,
        use_stored=use_stored,
        reference_stride=int(results.get("reference_stride", 1)),
    )
    mismatches: list[tuple[str, Any, Any]] = []
    checked = _diff(results, measured, "results", rtol, mismatches)
    return mismatches, checked


def _verify_quick(
    bundle_dir: Path, results: dict[str, Any], scenario: Any, rtol: float
) -> tuple[list[tuple[str, Any, Any]], int]:
    """The bundle's and fixed's sum rates re-measured; every ratio recomputed from the record.

    With a reference taken every k-th instant (`reference_stride` k > 1) the bundle's ratios to
    it are taken over those instants of its re-measured trace. Where a trace is shipped
    (scenarios/references/: the exhaustive's, K-means'), the recorded rates of that baseline
    are checked against it, and so are the bundle's window ratios to the exhaustive there."""
    from uavctl.planners import make_planner, planning_context
    from uavctl.planners.reference_trace import read_stored_trace, stored_exhaustive_trace
    from uavctl.ratios import mean_window_ratios
    from uavctl.train.evaluate import _windows_on_stride, run_trace
    from uavctl.train.reference import initial_positions

    seeds = [int(s) for s in results["seeds"]]
    n_t = int(results["instants"])
    stride = int(results.get("reference_stride", 1))
    reference = results.get("reference")
    context = planning_context(scenario)
    initial = initial_positions(scenario)
    traces: list[np.ndarray] = []
    fixed: list[float] = []
    for seed in seeds:
        walk = scenario.ue_trajectory(n_t, seed)
        for spec in (f"dqn:{bundle_dir}", "fixed"):
            planner = make_planner(spec, context, scenario)
            rates = run_trace(planner, scenario, walk, initial, seed)["sum_rate_bps"]
            if spec == "fixed":
                fixed.append(float(rates.mean()))
            else:
                traces.append(np.asarray(rates, dtype=np.float64))
    mine = [float(r.mean()) for r in traces]
    measured: dict[str, Any] = {
        "mean_sum_rate_bps_per_seed": mine,
        "mean_sum_rate_bps": float(np.mean(mine)),
        "baselines": {"fixed": {"mean_sum_rate_bps_per_seed": fixed,
                                "mean_sum_rate_bps": float(np.mean(fixed))}},
    }  # fmt: skip
    mismatches: list[tuple[str, Any, Any]] = []
    checked = 0
    for key in ("mean_sum_rate_bps_per_seed", "mean_sum_rate_bps"):
        checked += _diff(results.get(key), measured[key], f"results.{key}", rtol, mismatches)
    baselines = results.get("baselines", {})
    rec_fixed = baselines.get("fixed", {})
    for key in ("mean_sum_rate_bps_per_seed", "mean_sum_rate_bps"):
        checked += _diff(rec_fixed.get(key), measured["baselines"]["fixed"][key],
                         f"results.baselines.fixed.{key}", rtol, mismatches)  # fmt: skip
    # the recorded baselines against the traces shipped for them (the reference over its
    # instants, as it was recorded)
    for i, seed in enumerate(seeds):
        for name, entry in baselines.items():
            per_seed = entry.get("mean_sum_rate_bps_per_seed")
            if name == "fixed" or not per_seed:
                continue
            if name == "exhaustive":
                every = stride if name == reference else 1
                exh = stored_exhaustive_trace(scenario, seed, n_t, every)
                stored = None if exh is None else exh.sum_rate_bps
            else:
                stored = read_stored_trace(name, scenario, seed, n_t)
            if stored is not None:
                checked += _diff(per_seed[i], float(np.mean(stored)),
                                 f"results.baselines.{name}.mean_sum_rate_bps_per_seed[{i}]",
                                 rtol, mismatches)  # fmt: skip
    # ratios: measured own rates over the recorded rates of what they are a ratio to
    entries = {"": results, **{f"baselines.{k}.": v for k, v in baselines.items()}}
    rates = {k.split(".")[1] if k else "self": v.get("mean_sum_rate_bps_per_seed")
             for k, v in entries.items()}  # fmt: skip
    rates["self"] = mine
    rates["fixed"] = fixed
    for prefix, entry in entries.items():
        name = prefix.split(".")[1] if prefix else "self"
        for key, value in entry.items():
            if not (key.startswith("ratio_to_") and key.endswith("_per_seed")):
                continue
            base = key[len("ratio_to_") : -len("_per_seed")]
            if base not in rates or rates[base] is None or rates[name] is None:
                continue
            own = rates[name]
            if base == reference and stride > 1:
                if name != "self":
                    continue  # a baseline's rates over the reference's instants are not recorded
                own = [float(r[::stride].mean()) for r in traces]  # over the reference's instants
            expect = [a / b for a, b in zip(own, rates[base], strict=True)]
            checked += _diff(value, expect, f"results.{prefix}{key}", rtol, mismatches)
            mean_key = key[: -len("_per_seed")]
            if mean_key in entry:
                checked += _diff(entry[mean_key], float(np.mean(expect)),
                                 f"results.{prefix}{mean_key}", rtol, mismatches)  # fmt: skip
    # window ratios to the exhaustive: the mean and the worst follow from the per-walk ones,
    # which are re-measured on the walks whose exhaustive trace is shipped
    windows = results.get("window_ratios_to_exhaustive_per_seed")
    if windows:
        mean_w = mean_window_ratios(windows)
        checked += _diff(results.get("window_ratios_to_exhaustive"), mean_w,
                         "results.window_ratios_to_exhaustive", rtol, mismatches)  # fmt: skip
        checked += _diff(results.get("min_window_ratio_to_exhaustive"),
                         min(w["ratio"] for w in mean_w),
                         "results.min_window_ratio_to_exhaustive", rtol, mismatches)  # fmt: skip
    if reference == "exhaustive" and windows:
        window = int(results.get("window", 50))
        for i, seed in enumerate(seeds):
            exh = stored_exhaustive_trace(scenario, seed, n_t, stride)
            if exh is None:
                continue
            expect_w = _windows_on_stride(traces[i][::stride], exh.sum_rate_bps, window,
                                          stride, n_t)  # fmt: skip
            checked += _diff(windows[i], expect_w,
                             f"results.window_ratios_to_exhaustive_per_seed[{i}]", rtol,
                             mismatches)  # fmt: skip
    return mismatches, checked


# --- ensembles: several bundles as one ---------------------------------------------------------


def merge_weights(
    members: list[list[tuple[np.ndarray, np.ndarray]]],
) -> list[tuple[np.ndarray, np.ndarray]]:
    """K per-agent MLPs of one depth and activation → one MLP whose Q is the mean of theirs.

    The first layer's units are the members' side by side (they share the input), each hidden
    layer is block-diagonal (member k's units feed only member k's), and the output layer sums
    the blocks with weight 1/K and averages the biases. An elementwise activation keeps the
    blocks apart, so Q(s) = mean_k Q_k(s) up to float32 rounding."""
    k = len(members)
    depth = len(members[0])
    if k < 2 or any(len(m) != depth for m in members):
        raise ValueError("merge: give at least two MLPs of one depth")
    out: list[tuple[np.ndarray, np.ndarray]] = []
    for i in range(depth):
        ws = [np.asarray(m[i][0], np.float32) for m in members]
        bs = [np.asarray(m[i][1], np.float32) for m in members]
        if i == 0:
            w = np.concatenate(ws, axis=2)  # (A, D, ΣH)
            b = np.concatenate(bs, axis=1)
        elif i < depth - 1:
            n_agents = ws[0].shape[0]
            rows, cols = sum(x.shape[1] for x in ws), sum(x.shape[2] for x in ws)
            w = np.zeros((n_agents, rows, cols), np.float32)
            r = c = 0
            for x in ws:
                w[:, r : r + x.shape[1], c : c + x.shape[2]] = x
                r, c = r + x.shape[1], c + x.shape[2]
            b = np.concatenate(bs, axis=1)
        else:
            w = np.concatenate(ws, axis=1) / np.float32(k)  # (A, ΣH, n_actions)
            b = np.mean(np.stack(bs), axis=0, dtype=np.float32)
        out.append((w.astype(np.float32), b.astype(np.float32)))
    return out


def ensemble_members(
    weights: list[tuple[np.ndarray, np.ndarray]], members: list[dict[str, Any]]
) -> list[list[tuple[np.ndarray, np.ndarray]]] | None:
    """A merged bundle's weights split back into its members' (`merge_weights` inverted), from
    the `hidden_sizes` its policy.json records for each; None unless they fit and every hidden
    layer is exactly block-diagonal (a merged bundle fine-tuned since is one dense network).
    With one hidden layer there is no hidden-to-hidden layer to show whether it was fine-tuned
    since, so it is never split (it counts as one member).
    Each member's output bias is the merged one: merging again averages the biases, so only
    their mean counts, and that is kept."""
    k = len(members)
    sizes = [tuple(int(h) for h in m.get("hidden_sizes") or ()) for m in members]
    depth = len(weights) - 1
    if k < 2 or depth < 2 or any(len(h) != depth for h in sizes):
        return None
    ends = [np.cumsum([0, *(h[i] for h in sizes)]) for i in range(depth)]  # per hidden layer
    if any(int(e[-1]) != weights[i][0].shape[2] for i, e in enumerate(ends)):
        return None
    out: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in range(k)]
    for i, (w, b) in enumerate(weights):
        cols = ends[i] if i < depth else None
        rows = ends[i - 1] if i > 0 else None
        if rows is not None and cols is not None:  # a hidden layer: only its diagonal blocks
            kept = np.zeros_like(w)
            for j in range(k):
                r, c = slice(rows[j], rows[j + 1]), slice(cols[j], cols[j + 1])
                kept[:, r, c] = w[:, r, c]
            if not np.array_equal(kept, w):
                return None
        for j in range(k):
            if cols is not None:
                c = slice(cols[j], cols[j + 1])
                r = slice(rows[j], rows[j + 1]) if rows is not None else slice(None)
                out[j].append((w[:, r, c].copy(), b[:, c].copy()))
            else:  # the output layer: member j's rows, × K (the merge divided by it)
                r = slice(rows[j], rows[j + 1])  # type: ignore[index]
                out[j].append(((w[:, r, :] * np.float32(k)).astype(np.float32), b.copy()))
    return out


def _member_where(member: dict[str, Any]) -> str:
    """A member's path, and the merged bundle(s) it came from: 'A (inside B, inside C)'."""
    where, via = str(member.get("path")), member.get("via")
    inside = []
    while isinstance(via, dict):
        inside.append(f"inside {via.get('path')}")
        via = via.get("via")
    return f"{where} ({', '.join(inside)})" if inside else where


def merge_bundles(
    paths: list[str | Path],
    out_dir: str | Path,
    command: list[str] | None = None,
    write_onnx: bool = False,
) -> Path:
    """Write bundle `out_dir` that acts as `dqn-ensemble:A,B,…` (mean Q of the members) in one
    MLP (`merge_weights`). The members must share observation encoding, fleet, actions, step,
    scenario and initial positions; policy.json lists each member (path, hash, training command
    and wall time) under `ensemble`, and its `results` start empty (`uavctl bundle measure`).
    A merged bundle given as a member is split into its own members first
    (`ensemble_members`), so that every original member weighs the same; each is listed with
    `via`, the merged bundle it came from."""
    from uavctl.policy.bundle import POLICY_JSON, BundleError, load_bundle
    from uavctl.recording import sha256_file

    if len(paths) < 2:
        raise ValueError(f"merge: give at least two bundles, got {len(paths)}")
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"merge: --out {out} exists and is not empty")
    bundles = [load_bundle(p) for p in paths]
    lead = bundles[0]
    checks = {
        "network type": lambda b: type(b.network).__name__,
        "observation": lambda b: b.observation.to_json(),
        "n_uavs": lambda b: b.network.n_agents,
        "network.activation": lambda b: b.network.activation,
        "network.n_actions": lambda b: b.network.n_actions,
        "actions": lambda b: b.metadata.get("actions"),
        "step_m": lambda b: b.metadata.get("step_m"),
        "scenario.content_hash": lambda b: (b.metadata.get("scenario") or {}).get("content_hash"),
        "initial_uav_xy_m": lambda b: b.metadata.get("initial_uav_xy_m"),
    }
    if not isinstance(lead.network, NetworkSpec):
        raise BundleError(f"{lead.path}: a deep-set bundle; merge takes per-agent MLP bundles")
    for other in bundles[1:]:
        for name, value in checks.items():
            if value(other) != value(lead):
                raise BundleError(
                    f"merge: {other.path}: field {name} = {value(other)!r} is not {lead.path}'s "
                    f"{value(lead)!r}"
                )
    nets = [b.network for b in bundles if isinstance(b.network, NetworkSpec)]
    if len({len(n.hidden_sizes) for n in nets}) != 1:
        sizes = [n.hidden_sizes for n in nets]
        raise BundleError(f"merge: the members' network depths differ: {sizes}")
    # a merged bundle among them counts as its members, each once (not as one member)
    member_weights: list[list[tuple[np.ndarray, np.ndarray]]] = []
    members: list[dict[str, Any]] = []
    for path, b, net in zip(paths, bundles, nets, strict=True):
        if b.action_filter is not None:  # the merged bundle would fly without it, silently
            raise BundleError(
                f"merge: {path}/{POLICY_JSON}: field action_filter = "
                f"{b.action_filter.to_json()!r}: merge the unguarded bundles, then "
                "`uavctl bundle guard` the merged one"
            )
        recorded = list((b.metadata.get("ensemble") or {}).get("members") or [])
        split = ensemble_members(list(b.weights), recorded) if recorded else None
        if split is not None:
            digest = sha256_file(Path(b.path or path) / POLICY_JSON)
            member_weights.extend(split)
            for m in recorded:  # an earlier `via` (a merge of merges) stays, nested
                via = {"path": str(path), "policy_json_sha256": digest}
                if "via" in m:
                    via["via"] = m["via"]
                members.append({**m, "via": via})
            continue
        progress = b.metadata.get("training_progress") or {}
        member_weights.append(list(b.weights))
        members.append(
            {
                "path": str(path),
                "policy_json_sha256": sha256_file(Path(b.path or path) / POLICY_JSON),
                "hidden_sizes": list(net.hidden_sizes),
                "command": b.metadata.get("command") or [],
                "export_command": b.metadata.get("export_command") or [],
                "training_wall_s": progress.get("wall_s"),
                "parent": (b.metadata.get("training") or {}).get("init_bundle") or None,
            }
        )
    seen: dict[str, str] = {}
    for m in members:  # a member twice would weigh twice, silently
        where = _member_where(m)
        # a member recorded without its hash is known by its path alone
        key = str(m.get("policy_json_sha256") or f"path:{m.get('path')}")
        if key in seen:
            raise BundleError(
                f"merge: member {where} is {seen[key]} again ({key[:19]}…): each member once"
            )
        seen[key] = where
    weights = merge_weights(member_weights)
    network = NetworkSpec(
        n_agents=nets[0].n_agents,
        obs_dim=nets[0].obs_dim,
        hidden_sizes=tuple(int(w.shape[2]) for w, _ in weights[:-1]),
        n_actions=nets[0].n_actions,
        activation=nets[0].activation,
    )
    meta: dict[str, Any] = {
        "preset": lead.metadata.get("preset"),
        "step_m": lead.metadata["step_m"],
        "scenario": lead.metadata.get("scenario"),
        "initial_uav_xy_m": lead.metadata.get("initial_uav_xy_m"),
        # online learning fine-tunes the merged MLP with the first member's settings
        "training": lead.metadata.get("training"),
        "ensemble": {
            "combination": "mean of the members' Q-values (one block-diagonal MLP)",
            "members": members,
        },
        "results": {},
        "command": command or [],
        "export_command": command or [],
        "packages": package_versions(),
    }
    return save_bundle(out, network, lead.observation, weights, meta, write_onnx=write_onnx)


def guard_bundle(
    path: str | Path,
    out_dir: str | Path,
    max_loss_pct: float,
    command: list[str] | None = None,
    write_onnx: bool = False,
    max_scored_links: int | None = None,
) -> Path:
    """Write bundle `out_dir`: `path`'s network and weights with a `gain-margin` action filter
    (`uavctl.policy.action_filter`): each UAV's greedy move among those within `max_loss_pct`
    points of its best move's immediate gain (only where M·5·U ≤ `max_scored_links`, if
    given). policy.json names the source (`derived_from`:
    path, policy.json SHA-256, its commands); its `results` start empty (`uavctl bundle
    measure`), since the filter changes what the bundle does."""
    from uavctl.policy.action_filter import ActionFilterError, GainMargin
    from uavctl.policy.bundle import POLICY_JSON, BundleError, gains_unread, load_bundle

    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"guard: --out {out} exists and is not empty")
    source = load_bundle(path)
    if source.action_filter is not None:
        raise BundleError(
            f"{Path(source.path or path) / POLICY_JSON}: field action_filter = "
            f"{source.action_filter.to_json()} is set already; guard the unfiltered bundle"
        )
    observation, network = _with_move_gains(source.observation, source.network)
    try:
        action_filter = GainMargin.for_observation(max_loss_pct, observation, max_scored_links)
    except ActionFilterError as exc:
        raise BundleError(f"{Path(source.path or path) / POLICY_JSON}: {exc}") from None
    if max_scored_links is not None and not gains_unread(network, action_filter):
        raise BundleError(
            f"{Path(source.path or path) / POLICY_JSON}: --max-scored-links needs a network "
            "that does not read the move gains (an ego-set v1 deep set); this one reads them"
        )
    meta = _derived_metadata(source, path, command)
    meta["action_filter"] = action_filter.to_json()
    return save_bundle(out, network, observation, source.weights, meta, write_onnx=write_onnx)


# what a bundle derived from another without training (guard, forecast) keeps of its source
_DERIVED_KEEPS = (
    "preset",
    "step_m",
    "scenario",
    "initial_uav_xy_m",
    "training",
    "ensemble",
    "fleet_agnostic",
    "trained_ranges",
    "action_filter",
    "ue_forecast",
)


def _derived_metadata(source: Any, path: str | Path, command: list[str] | None) -> dict[str, Any]:
    """policy.json fields of a bundle derived from `source` (at `path`) without training: what it
    keeps of the source, `derived_from` naming it (the source's own nested), empty `results`
    (the derived bundle acts differently: `uavctl bundle measure`), this command."""
    from uavctl.policy.bundle import POLICY_JSON, BundleError
    from uavctl.recording import sha256_file

    if source.route_prior is not None:
        raise BundleError(
            f"{Path(source.path or path) / POLICY_JSON}: field route_prior is set; derive from "
            "the bundle it was added to (its route file is not carried)"
        )
    meta: dict[str, Any] = {k: source.metadata[k] for k in _DERIVED_KEEPS if k in source.metadata}
    progress = source.metadata.get("training_progress") or {}
    meta["derived_from"] = {
        "path": str(path),
        "policy_json_sha256": sha256_file(Path(source.path or path) / POLICY_JSON),
        "command": source.metadata.get("command") or [],
        "export_command": source.metadata.get("export_command") or [],
        "training_wall_s": progress.get("wall_s"),
    }
    if source.metadata.get("derived_from"):
        meta["derived_from"]["derived_from"] = source.metadata["derived_from"]
    meta["results"] = {}
    meta["command"] = command or []
    meta["export_command"] = command or []
    meta["packages"] = package_versions()
    return meta


def forecast_bundle(
    path: str | Path,
    out_dir: str | Path,
    lead_instants: int,
    history_instants: int,
    command: list[str] | None = None,
    write_onnx: bool = False,
    move_gains_on: str = "forecast",
    guard_on: str | None = None,
) -> Path:
    """Write bundle `out_dir`: `path`'s network, weights and action filter, seeing each UE at
    its constant-velocity forecast `lead_instants` ahead from its last `history_instants`, its
    move gains scored on the forecast or the present UEs (`move_gains_on`; the action filter's
    apart with `guard_on`; `uavctl.policy.ue_forecast`). policy.json names the source
    (`derived_from`, with the source's own `derived_from` nested); its `results` start empty
    (`uavctl bundle measure`), since the forecast changes what the bundle does."""
    from uavctl.policy.bundle import POLICY_JSON, BundleError, load_bundle
    from uavctl.policy.ue_forecast import UEForecast, UEForecastError

    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"forecast: --out {out} exists and is not empty")
    source = load_bundle(path)
    where = Path(source.path or path) / POLICY_JSON
    if source.ue_forecast is not None:
        raise BundleError(
            f"{where}: field ue_forecast = {source.ue_forecast.to_json()} is set already; "
            "forecast the bundle without one"
        )
    try:
        forecast = UEForecast(lead_instants, history_instants, move_gains_on, guard_on)
    except UEForecastError as exc:
        raise BundleError(f"forecast: {exc}") from None
    field = forecast.present_field_unfit(source.observation.ends_with_move_gains)
    if field is not None:
        obs = source.observation
        flag = "--" + field.replace("_", "-")
        raise BundleError(
            f"{where}: encoding {obs.encoding!r} v{obs.version} does not end with the move "
            f"gains, so they cannot be scored on the present UEs ({flag} present)"
        )
    if forecast.guard_gains_on != forecast.move_gains_on and source.action_filter is None:
        raise BundleError(
            f"{where}: no action_filter, so --guard-on {forecast.guard_gains_on} has nothing "
            "to apply to"
        )
    meta = _derived_metadata(source, path, command)
    meta["ue_forecast"] = forecast.to_json()
    return save_bundle(
        out, source.network, source.observation, source.weights, meta, write_onnx=write_onnx
    )


def planned_route_prior(
    scenario: Any,
    initial_uav_xy_m: Any,
    training_walks: tuple[int, ...],
    max_loss_pct: float,
    max_schedule_distance: float,
    cache_dir: str | Path | None = None,
    scenario_path: str | None = None,
    max_loss_pct_from: tuple[tuple[int, float], ...] = (),
    off_route_max_loss_pct: float | None = None,
) -> Any:
    """The `RoutePrior` of the route `planned-route:WALKS` flies from `initial_uav_xy_m` on
    `scenario` (the route oracle on `training_walks`, cached as the planner caches it) and the
    schedule of those walks' mean quarter shares (`uavctl.policy.route_prior`)."""
    from uavctl.planners import planning_context
    from uavctl.planners.planned_route import PlannedRoutePlanner
    from uavctl.planners.route_oracle import DEFAULT_CACHE_DIR
    from uavctl.policy.route_prior import RoutePrior, crowd_schedule

    walks = tuple(int(w) for w in training_walks)
    context = planning_context(scenario)
    planner = PlannedRoutePlanner(
        context, scenario, walks, cache_dir=cache_dir or DEFAULT_CACHE_DIR
    )
    solution = planner.plan_route(initial_uav_xy_m)
    area = (context.area_width_m, context.area_height_m)
    shares = crowd_schedule([scenario.ue_trajectory(scenario.instants, w) for w in walks], area)
    planned_on = {
        "scenario": scenario_path or scenario.name,
        "scenario_hash": scenario.content_hash,
        "walks": list(walks),
        "planner": "planned-route:" + ",".join(str(w) for w in walks),
        "objective_mean_channel_bps": solution.objective_bps,
    }
    return RoutePrior(solution.route_xy_m, shares, max_loss_pct, max_schedule_distance, planned_on,
                      tuple(max_loss_pct_from), off_route_max_loss_pct)  # fmt: skip


def route_prior_bundle(
    path: str | Path,
    out_dir: str | Path,
    training_walks: tuple[int, ...],
    max_loss_pct: float,
    max_schedule_distance: float,
    command: list[str] | None = None,
    cache_dir: str | Path | None = None,
    max_loss_pct_from: tuple[tuple[int, float], ...] = (),
    off_route_max_loss_pct: float | None = None,
) -> Path:
    """Write bundle `out_dir`: `path` with a route prior (`uavctl.policy.route_prior`). The
    route is the one `planned-route:WALKS` flies from the bundle's own start on its scenario
    (the route oracle on `training_walks`, cached as the planner caches it), and the schedule
    is those walks' mean quarter shares at every instant. `off_route_max_loss_pct` narrows the
    bundle's action filter once the route is off. Its `results` start empty (`uavctl bundle
    measure`)."""
    from uavctl.policy.bundle import POLICY_JSON, BundleError, load_bundle
    from uavctl.policy.route_prior import (
        ROUTE_FILE,
        RoutePriorError,
        check_margin_phases,
        check_off_route_margin,
        check_thresholds,
    )
    from uavctl.scenario import load_scenario

    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"route-prior: --out {out} exists and is not empty")
    try:  # before the planning, which takes minutes
        check_thresholds(max_loss_pct, max_schedule_distance)
        check_margin_phases(list(max_loss_pct_from))
        check_off_route_margin(off_route_max_loss_pct)
    except RoutePriorError as exc:
        raise BundleError(f"route-prior: {exc}") from None
    source = load_bundle(path)
    where = Path(source.path or path) / POLICY_JSON
    if source.route_prior is not None:
        raise BundleError(f"{where}: field route_prior is set already")
    if off_route_max_loss_pct is not None and source.action_filter is None:
        raise BundleError(
            f"{where}: no field action_filter for --off-route-max-loss-pct "
            f"{off_route_max_loss_pct:g} to narrow (uavctl bundle guard adds one)"
        )
    if source.fleet_agnostic:
        raise BundleError(f"{where}: a fleet-agnostic bundle has no fixed fleet for a route")
    if not source.observation.ends_with_move_gains:
        obs = source.observation
        raise BundleError(
            f"{where}: encoding {obs.encoding!r} v{obs.version} does not end with the move "
            "gains, which judge the route's moves"
        )
    start = source.initial_uav_xy_m
    if start is None:
        raise BundleError(f"{where}: field initial_uav_xy_m: missing (the route's start)")
    scenario_field = source.metadata.get("scenario") or {}
    if not scenario_field.get("path"):
        raise BundleError(f"{where}: field scenario.path: missing (the scenario to plan on)")
    scenario = load_scenario(str(scenario_field["path"]))
    if scenario_field.get("content_hash") not in (None, scenario.content_hash):
        raise BundleError(
            f"{where}: field scenario.content_hash = {scenario_field.get('content_hash')!r}, "
            f"but {scenario_field.get('path')} now has {scenario.content_hash}"
        )
    walks = tuple(int(w) for w in training_walks)
    if scenario.seeds.walk in walks:
        raise BundleError(
            f"route-prior: --walks {list(walks)} holds the scenario's own walk seed "
            f"{scenario.seeds.walk}; plan on training walks only"
        )
    try:
        prior = planned_route_prior(scenario, start, walks, max_loss_pct, max_schedule_distance,
                                    cache_dir, str(scenario_field["path"]),
                                    tuple(max_loss_pct_from), off_route_max_loss_pct)  # fmt: skip
    except RoutePriorError as exc:
        raise BundleError(f"route-prior: {exc}") from None
    meta = _derived_metadata(source, path, command)
    meta["route_prior"] = prior.to_json()
    return save_bundle(
        out, source.network, source.observation, source.weights, meta,
        extra_files={ROUTE_FILE: prior.file_bytes()},
    )  # fmt: skip


# policy.json fields that `save_bundle` writes itself from the network, weights and files
STRUCTURAL_FIELDS = (
    "format", "format_version", "name", "network", "observation", "actions", "n_uavs",
    "weights", "onnx", "files",
)  # fmt: skip


def repack_bundle(
    path: str | Path, out_dir: str | Path | None, command: list[str] | None = None
) -> Path:
    """Write bundle `out_dir` (None: `path` itself, swapped in atomically by `save_bundle`):
    `path` again in the current storage format (a merged ensemble's hidden layers as their
    blocks, `uavctl.policy.bundle`), with the same network, weights,
    metadata, results and extra files. The weights load back to the same arrays, so the
    results still hold: `uavctl bundle verify` re-measures them. policy.json records the repack
    (`repacked`: the command, the previous weights file's SHA-256)."""
    from uavctl.policy.bundle import load_bundle

    source = load_bundle(path)
    root = Path(source.path or path)
    out = root if out_dir is None else Path(out_dir)
    if out_dir is not None and out.exists() and any(out.iterdir()):
        raise FileExistsError(f"repack: --out {out} exists and is not empty")
    doc = source.metadata
    meta = {k: v for k, v in doc.items() if k not in STRUCTURAL_FIELDS}
    meta["repacked"] = {
        "command": command or [],
        "weights_sha256_before": (doc.get("weights") or {}).get("sha256"),
    }
    extra = {name: (root / name).read_bytes() for name in doc.get("files") or {}}
    return save_bundle(
        out,
        source.network,
        source.observation,
        source.weights,
        meta,
        write_onnx="onnx" in doc,
        extra_files=extra,
    )


# encodings whose next version is the same values followed by the move gains, which a network
# of the first version can be told to skip (deep-set `unread_dim`)
GAIN_VERSIONS = {("ego-set", 1): 2}


def _with_move_gains(observation: Any, network: Any) -> tuple[Any, Any]:
    """The observation and network a `gain-margin` filter can run on: unchanged where the
    encoding has move gains (or has no version with them: the filter refuses it); an `ego-set`
    v1 deep set reads v2 (v1 + the fleet-scaled move gains) and skips the gains."""
    import dataclasses

    from uavctl.policy.deepset import DeepSetSpec

    version = GAIN_VERSIONS.get((observation.encoding, observation.version))
    if version is None or not isinstance(network, DeepSetSpec) or network.unread_dim:
        return observation, network
    upgraded = ObservationSpec.from_json({**observation.to_json(), "version": version})
    return upgraded, dataclasses.replace(network, unread_dim=upgraded.obs_dim - network.read_dim)
