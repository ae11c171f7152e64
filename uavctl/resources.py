"""Shipped scenarios and policy bundles, found wherever uavctl is installed; the user cache folder.

The repository keeps them at its top level (`scenarios/`, `policies/`); a wheel carries the same
files as the package data `uavctl._shipped.scenarios` / `uavctl._shipped.policies` (mapped in
pyproject.toml, not copied in git). `resolve_scenario("paper")` and `resolve_policy("paper-dqn")`
turn a bare name into the shipped file; anything that exists as a path is that path.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

SCENARIO_SUFFIX = ".toml"
POLICY_MARKER = "policy.json"


class ResourceError(ValueError):
    """A bare name that names no shipped scenario or policy (and no file)."""


def _shipped_dir(kind: str) -> Path | None:
    """The folder of shipped `kind` ("scenarios" or "policies"), installed or in a checkout."""
    # `uavctl._shipped` is a regular package; its data folders have no __init__.py (they are the
    # repository's folders), so they are reached through it, not imported
    root = resources.files("uavctl._shipped") / kind
    if isinstance(root, Path) and root.is_dir():  # installed from a wheel (on disk, not zipped)
        return root
    # a source checkout used in place (PYTHONPATH or an editable install): the top-level folder
    checkout = Path(__file__).resolve().parent.parent / kind
    return checkout if checkout.is_dir() else None


def shipped_scenarios() -> dict[str, Path]:
    """name → file of every shipped scenario, sorted by name."""
    root = _shipped_dir("scenarios")
    if root is None:
        return {}
    return {p.stem: p for p in sorted(root.glob(f"*{SCENARIO_SUFFIX}"))}


def shipped_policies() -> dict[str, Path]:
    """name → folder of every shipped policy bundle, sorted by name."""
    root = _shipped_dir("policies")
    if root is None:
        return {}
    return {p.name: p for p in sorted(root.iterdir()) if (p / POLICY_MARKER).is_file()}


def _is_bare(name: str) -> bool:
    return os.sep not in name and "/" not in name and name not in (".", "..")


def resolve_scenario(name_or_path: str | Path) -> Path:
    """A scenario path as given if it exists, else a shipped scenario by bare name (`paper`)."""
    path = Path(name_or_path)
    if path.exists():
        return path
    text = str(name_or_path)
    shipped = shipped_scenarios()
    stem = text[: -len(SCENARIO_SUFFIX)] if text.endswith(SCENARIO_SUFFIX) else text
    if _is_bare(text) and stem in shipped:
        return shipped[stem]
    if _is_bare(text):
        raise ResourceError(
            f"{text}: no such scenario file and no shipped scenario of that name "
            f"(shipped: {', '.join(shipped) or 'none'}; `uavctl scenarios` lists them)"
        )
    raise ResourceError(f"{text}: no such scenario file")


def resolve_policy(name_or_path: str | Path) -> Path:
    """A bundle folder as given if it exists, else a shipped bundle by bare name (`paper-dqn`)."""
    path = Path(name_or_path)
    if path.exists():
        return path
    text = str(name_or_path).rstrip("/")
    shipped = shipped_policies()
    if _is_bare(text) and text in shipped:
        return shipped[text]
    if _is_bare(text):
        raise ResourceError(
            f"{text}: no such policy bundle folder and no shipped policy of that name "
            f"(shipped: {', '.join(shipped) or 'none'}; `uavctl policies` lists them)"
        )
    raise ResourceError(f"{text}: no such policy bundle folder")


def shipped_policy(name: str) -> Path | None:
    """The shipped bundle `name`, or None when this installation has none of that name."""
    return shipped_policies().get(name)


def cache_dir() -> Path:
    """Per-user cache of reference results (`$UAVCTL_CACHE_DIR`, else XDG, else ~/.cache)."""
    explicit = os.environ.get("UAVCTL_CACHE_DIR")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "uavctl"
