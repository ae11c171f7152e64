"""Follow any crowd: a deterministic family of crowd-motion variants of `scenarios/paper.toml`.

Every variant keeps the paper's area, GBS, fleet, channel, horizon and grid; only the users move
differently. Variant `i` is drawn from a generator keyed by (i, family tag), so the same index
always gives the same scenario (and the same content hash). What varies:

- how many crowds gather: 1–3 (each a UE group drifting to its own region),
- where: one of the four quarters, the centre, an edge strip, or a random rectangle,
- when: gather start (0–0.3 T), gather deadline, and disperse time; after gathering a crowd
  either walks home (the paper's schedule), moves on to a second region, or scatters freely,
- how fast: the UE speed (3–7 m/s, i.e. 15–35 m per instant) and each crowd's drift
  probability (how directed its walk is, 0.6–0.95),
- the share that moves (0.5–0.95 of the UEs in crowds; the rest walk freely),
- initial UE positions: the `ue_init` seed, and for some crowds a start region other than the
  whole area (the crowd starts clustered somewhere else).

Splits: `TRAIN` (indices 0–9999) for training, `HELD_OUT` (10000–10999) for evaluation only.
The hand-written held-out variants in `scenarios/variants/*.toml` are for people to read and
for fixed checks; they are not members of either split.

    python -m uavctl.variants --split held-out --count 3 --write runs/variants
"""

from __future__ import annotations

import argparse
import copy
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from uavctl.scenario import SCENARIO_DIR, Scenario, load_scenario, parse_scenario

FAMILY = "follow-any-crowd-1"
_FAMILY_TAG = 0xC40D1
BASE_SCENARIO = SCENARIO_DIR / "paper.toml"
HAND_WRITTEN_DIR = SCENARIO_DIR / "variants"
TRAIN = range(0, 10_000)
HELD_OUT = range(10_000, 11_000)
SPLITS = {"train": TRAIN, "held-out": HELD_OUT}

WHERE_KINDS = ("quarter", "centre", "edge", "random")


def _regions(width: float, height: float) -> dict[str, list[list[float]]]:
    w2, h2 = width / 2, height / 2
    edge_w, edge_h = width / 5, height / 5
    return {
        "quarter": [
            [0.0, 0.0, w2, h2],  # SW: the paper's Section 1
            [w2, 0.0, width, h2],  # SE
            [0.0, h2, w2, height],  # NW
            [w2, h2, width, height],  # NE
        ],
        "centre": [[width / 4, height / 4, 3 * width / 4, 3 * height / 4]],
        "edge": [
            [0.0, 0.0, width, edge_h],  # south
            [0.0, height - edge_h, width, height],  # north
            [0.0, 0.0, edge_w, height],  # west
            [width - edge_w, 0.0, width, height],  # east
        ],
    }


def _rect(rng: np.random.Generator, width: float, height: float) -> list[float]:
    kind = WHERE_KINDS[int(rng.integers(len(WHERE_KINDS)))]
    if kind == "random":
        w = float(rng.uniform(0.16, 0.5)) * width
        h = float(rng.uniform(0.16, 0.5)) * height
        x0 = float(rng.uniform(0.0, width - w))
        y0 = float(rng.uniform(0.0, height - h))
        return [round(x0), round(y0), round(x0 + w), round(y0 + h)]
    options = _regions(width, height)[kind]
    return list(options[int(rng.integers(len(options)))])


def _base_tree() -> dict[str, Any]:
    return tomllib.loads(BASE_SCENARIO.read_text(encoding="utf-8"))


def variant_tree(index: int, base: dict[str, Any] | None = None) -> dict[str, Any]:
    """The TOML tree of variant `index` (the paper's, with the [ues] table redrawn)."""
    if index < 0:
        raise ValueError(f"variant index must be ≥ 0, got {index}")
    tree = copy.deepcopy(base if base is not None else _base_tree())
    width, height = float(tree["area"]["width_m"]), float(tree["area"]["height_m"])
    rng = np.random.default_rng([int(index), _FAMILY_TAG])
    n_crowds = int(rng.choice([1, 2, 3], p=[0.45, 0.35, 0.2]))
    moving = float(rng.uniform(0.5, 0.95))
    weights = rng.dirichlet(np.full(n_crowds, 3.0))
    shares = [round(moving * float(w), 3) for w in weights]
    ue_speed = round(float(rng.uniform(3.0, 7.0)), 2)
    groups: list[dict[str, Any]] = []
    described: list[str] = []
    for k in range(n_crowds):
        start = round(float(rng.uniform(0.0, 0.3)), 3)
        gather = round(float(rng.uniform(start + 0.2, min(start + 0.55, 0.8))), 3)
        disperse = round(float(rng.uniform(gather + 0.05, 0.95)), 3)
        target = _rect(rng, width, height)
        after = str(rng.choice(["home", "move-on", "scatter"], p=[0.5, 0.3, 0.2]))
        legs: list[dict[str, Any]] = []
        if start >= 0.02:
            legs.append({"until": start, "target": "free"})
        legs.append({"until": gather, "target": target})
        legs.append({"until": disperse, "target": target})  # the crowd stays gathered
        if after == "move-on":
            second = _rect(rng, width, height)
            legs.append({"until": 1.0, "target": second})
            after = f"moves on to {second}"
        else:
            legs.append({"until": 1.0, "target": "home" if after == "home" else "free"})
        group: dict[str, Any] = {
            "name": f"crowd{k + 1}",
            "share": shares[k],
            "drift_probability": round(float(rng.uniform(0.6, 0.95)), 3),
            "legs": legs,
        }
        if rng.random() < 0.3:
            group["start"] = _rect(rng, width, height)
        groups.append(group)
        described.append(
            f"{shares[k]:.0%} to {target} from {start:g}T by {gather:g}T, {after} at {disperse:g}T"
        )
    rest = round(1.0 - sum(shares), 6)
    if rest > 1e-9:
        groups.append({"name": "wandering", "share": rest, "start": "area",
                       "legs": [{"until": 1.0, "target": "free"}]})  # fmt: skip
    else:  # shares rounding to exactly the whole: the last crowd takes the remainder
        groups[-1]["share"] = round(groups[-1]["share"] + rest, 6)
    tree["name"] = f"paper-variant-{index:05d}"
    tree["description"] = (
        f"{FAMILY} #{index}: paper area/fleet/channel; UEs at {ue_speed:g} m/s; "
        + "; ".join(described)
    )
    tree["ues"] = {"count": tree["ues"]["count"], "speed_m_s": ue_speed, "groups": groups}
    tree["seeds"] = {**tree["seeds"], "ue_init": 1000 + int(index)}
    return tree


def variant(index: int) -> Scenario:
    """Variant `index` of the family, validated like any scenario file."""
    return parse_scenario(variant_tree(index), source=f"{FAMILY}#{index}")


def split(name: str, count: int | None = None) -> list[int]:
    """The first `count` indices of a split (`train` or `held-out`)."""
    if name not in SPLITS:
        raise ValueError(f"unknown split {name!r}; known: {', '.join(SPLITS)}")
    indices = SPLITS[name]
    return list(indices if count is None else indices[:count])


def hand_written() -> list[Scenario]:
    """The hand-written held-out variants in scenarios/variants/ (sorted by file name)."""
    return [load_scenario(p) for p in sorted(HAND_WRITTEN_DIR.glob("*.toml"))]


def load_variant(spec: str) -> Scenario:
    """`variant:INDEX` → a family member; anything else → a scenario file."""
    if spec.startswith("variant:"):
        text = spec.split(":", 1)[1]
        if not text.isdigit():
            raise ValueError(f"{spec}: the index must be an integer ≥ 0")
        return variant(int(text))
    return load_scenario(spec)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(tree: dict[str, Any]) -> str:
    """TOML text of a scenario tree (the schema's shapes only: tables, arrays of tables)."""
    lines: list[str] = []
    scalars = {k: v for k, v in tree.items() if not isinstance(v, dict | list) or (
        isinstance(v, list) and not (v and isinstance(v[0], dict)))}  # fmt: skip
    for k, v in scalars.items():
        lines.append(f"{k} = {_toml_value(v)}")

    def emit_table(name: str, table: dict[str, Any]) -> None:
        lines.append("")
        lines.append(f"[{name}]")
        subtables = []
        for k, v in table.items():
            if isinstance(v, dict) or (isinstance(v, list) and v and isinstance(v[0], dict)):
                subtables.append((k, v))
            else:
                lines.append(f"{k} = {_toml_value(v)}")
        for k, v in subtables:
            if isinstance(v, dict):
                emit_table(f"{name}.{k}", v)
            else:
                for item in v:
                    lines.append("")
                    lines.append(f"[[{name}.{k}]]")
                    for kk, vv in item.items():
                        lines.append(f"{kk} = {_toml_value(vv)}")

    for k, v in tree.items():
        if k in scalars:
            continue
        if isinstance(v, dict):
            emit_table(k, v)
        else:
            for item in v:
                lines.append("")
                lines.append(f"[[{k}]]")
                for kk, vv in item.items():
                    lines.append(f"{kk} = {_toml_value(vv)}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from uavctl.io import atomic_write_text

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--split", choices=tuple(SPLITS), default="held-out")
    parser.add_argument("--count", type=int, default=5)
    parser.add_argument("--write", metavar="DIR", default=None, help="write each as DIR/NAME.toml")
    ns = parser.parse_args(argv)
    for index in split(ns.split, ns.count):
        tree = variant_tree(index)
        scenario = parse_scenario(tree, source=f"{FAMILY}#{index}")
        print(f"{scenario.name} ({scenario.content_hash[:12]}): {scenario.description}")
        if ns.write:
            atomic_write_text(Path(ns.write) / f"{scenario.name}.toml", to_toml(tree))
    return 0


if __name__ == "__main__":
    sys.exit(main())
