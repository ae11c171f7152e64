"""Checks shared by the resume tests of both trainers: checkpoints and scalars, bit for bit."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import torch


def load_checkpoint(path: Path) -> dict[str, Any]:
    return torch.load(path, map_location="cpu", weights_only=True)


def assert_same(a: Any, b: Any, where: str) -> None:
    """Equal bit for bit: tensors by torch.equal, containers element by element."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), (where, a.keys(), b.keys())
        for k in a:
            assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    else:
        assert a == b, (where, a, b)


def scalar_rows(run_dir: Path) -> list[tuple[str, str, str, str]]:
    """(episode, global_step, name, value) of every row but the wall-clock ones."""
    with (run_dir / "scalars.csv").open(newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["episode", "global_step", "wall_s", "name", "value"]
    return [
        (ep, step, name, value)
        for ep, step, _wall_s, name, value in rows[1:]
        if name != "charts/agent_steps_per_s"
    ]
