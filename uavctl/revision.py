"""Which uavctl this is: the package version and, in a git checkout of it, the revision."""

from __future__ import annotations

import subprocess
from pathlib import Path

from uavctl import __version__

NOT_A_CHECKOUT = "not a git checkout"


def git_revision(short: bool = True) -> str | None:
    """The git revision of the checkout that holds this package (not of the working folder).

    `abc1234`, with `-dirty` when tracked files differ from it; None for an installed package.
    """
    package_dir = Path(__file__).resolve().parent
    checkout = package_dir.parent
    if not (checkout / ".git").exists():  # a wheel in site-packages: no checkout above it
        return None
    try:
        top = subprocess.run(
            ["git", "-C", str(checkout), "rev-parse", "--show-toplevel"],
            capture_output=True, text=True, timeout=5,
        )  # fmt: skip
        if top.returncode != 0 or Path(top.stdout.strip()).resolve() != checkout:
            return None
        rev = subprocess.run(
            ["git", "-C", str(checkout), "rev-parse", *(["--short"] if short else []), "HEAD"],
            capture_output=True, text=True, timeout=5,
        )  # fmt: skip
        if rev.returncode != 0 or not rev.stdout.strip():
            return None
        dirty = subprocess.run(
            ["git", "-C", str(checkout), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True, text=True, timeout=10,
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def version_text() -> str:
    """`uavctl 0.1.0 (git 939a427)` in a checkout, `uavctl 0.1.0 (not a git checkout)` else."""
    rev = git_revision()
    return f"uavctl {__version__} ({'git ' + rev if rev else NOT_A_CHECKOUT})"
