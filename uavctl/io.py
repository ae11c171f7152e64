"""Small file helpers: atomic writes (temp file + rename) so a crash never leaves half a file, and
the one rule for output folders: a command never writes into a folder that holds a result.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

DEFAULT_RUNS_DIR = Path("runs")


class OutputDirError(ValueError):
    """An output folder that cannot be used: it holds a result, or cannot be created."""


class OutputExistsError(OutputDirError):
    """An output folder that already holds something: no command overwrites or mixes results."""


def _read_umask() -> int:
    mask = os.umask(0o022)  # the only way to read it; set back at once (at import: no threads yet)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


def _normal_mode(path: str | Path) -> None:
    # mkstemp makes 0600 files; results are ordinary files: 0666 less the user's umask
    os.chmod(path, 0o666 & ~_UMASK)


def _nearest_existing(p: Path) -> Path:
    """`p` or its closest ancestor that exists (a dangling link counts: it is in the way)."""
    for candidate in (p, *p.parents):
        if candidate.is_symlink() or candidate.exists():
            return candidate
    return Path(".")  # not reached: a relative path's last parent is `.`, an absolute one's `/`


def _check_can_create(p: Path, flag: str) -> None:
    """Refuse (OutputDirError) a folder that could not be created: found only when the result is
    written, it would lose the whole run."""
    ancestor = _nearest_existing(p)
    if not ancestor.is_dir():
        raise OutputDirError(f"{flag} {p}: {ancestor} is not a folder, so {p} cannot be created")
    try:
        # a real try, removed at once: os.access says yes to root everywhere, and folders such
        # as /proc refuse new entries whatever their mode bits say
        os.rmdir(tempfile.mkdtemp(prefix=".uavctl-probe-", dir=ancestor))
    except OSError as exc:
        raise OutputDirError(
            f"{flag} {p}: cannot create a folder in {ancestor} ({exc.strerror or exc})"
        ) from None


def check_output_dir(path: str | Path, flag: str = "--out") -> Path:
    """Refuse a path that is a file or a folder with anything in it (OutputExistsError), or one
    whose folder could not be created or written to (OutputDirError). Leaves nothing behind."""
    p = Path(path)
    try:
        if p.is_symlink() or p.exists():
            if not p.is_dir():
                raise OutputExistsError(
                    f"{flag} {p}: exists and is not a folder; choose a new name"
                )
            entries = sorted(e.name for e in p.iterdir())
            if entries:
                shown = ", ".join(entries[:3]) + (", …" if len(entries) > 3 else "")
                what = "entry" if len(entries) == 1 else "entries"
                raise OutputExistsError(
                    f"{flag} {p}: already holds {len(entries)} {what} ({shown}); results are "
                    "never overwritten or mixed: choose a new folder"
                )
        _check_can_create(p, flag)
    except OSError as exc:  # e.g. a parent folder that may not be searched or listed
        raise OutputDirError(f"{flag} {p}: cannot use it ({exc.strerror or exc})") from None
    return p


def claim_output_dir(path: str | Path, flag: str = "--out") -> Path:
    """Create an empty output folder for a new result (refuses one that holds anything)."""
    p = check_output_dir(path, flag)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # e.g. the disk filled up, or a file appeared in the way meanwhile
        raise OutputDirError(
            f"{flag} {p}: cannot create the folder ({exc.strerror or exc})"
        ) from None
    return p


def fresh_output_dir(command: str, parent: str | Path = DEFAULT_RUNS_DIR) -> Path:
    """Create and return a new folder `parent/<command>-YYYYmmdd-HHMMSS[-N]` (never an old one)."""
    base = Path(parent) / f"{command}-{time.strftime('%Y%m%d-%H%M%S')}"
    Path(parent).mkdir(parents=True, exist_ok=True)
    for k in range(1, 1000):
        candidate = base if k == 1 else base.with_name(f"{base.name}-{k}")
        try:
            candidate.mkdir()  # atomic: two commands started in one second get two folders
        except FileExistsError:
            continue
        return candidate
    raise OutputExistsError(f"{base}: no free name after 999 tries")


def output_dir(path: str | Path | None, command: str, flag: str = "--out") -> Path:
    """The folder a command writes to: `path` if new (or empty), else a fresh default name."""
    if path is None:
        return fresh_output_dir(command)
    return claim_output_dir(path, flag)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        _normal_mode(tmp)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n")


def atomic_savefig(fig: Any, path: str | Path, **kwargs: Any) -> None:
    """Save a matplotlib figure atomically (PNG unless the suffix says otherwise)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.stem}.", suffix=target.suffix)
    os.close(fd)
    try:
        fig.savefig(tmp, **kwargs)
        _normal_mode(tmp)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
