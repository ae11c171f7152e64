"""Animation of a flight: `uavctl demo` flies JSBSim vehicles (real UDP loopback) and writes an
MP4 of its run; `uavctl replay RUN --animate` re-renders that real run as MP4 and GIF."""

from __future__ import annotations

import importlib.util
import itertools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.test_plotting import assert_legend_outside_the_area, drawn
from uavctl import plotting
from uavctl.cli import main as cli_main
from uavctl.plotting import animation
from uavctl.plotting.animation import (
    FIGSIZE_IN,
    FRAME_DPI,
    AnimationError,
    animate,
    frames_from_replay,
)
from uavctl.recording import load_run
from uavctl.replay import replay_run

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("flight_sim.cli") is None
    or importlib.util.find_spec("jsbsim") is None,
    reason="flight_sim / jsbsim not available",
)

INSTANTS = 5
DEMO_TIMEOUT_S = 300
FRAME_PX = (round(FIGSIZE_IN[0] * FRAME_DPI), round(FIGSIZE_IN[1] * FRAME_DPI))


def _mp4_frames(path: Path) -> tuple[int, tuple[int, int]]:
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    n = sum(1 for _ in reader)
    return n, tuple(meta["size"])


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """`uavctl demo` for a few instants: take-off, the shipped DQN policy, the animation."""
    out = tmp_path_factory.mktemp("demo") / "run"
    cmd = [sys.executable, "-m", "uavctl", "demo", "--instants", str(INSTANTS), "--out", str(out)]
    proc = subprocess.run(
        [*cmd, "--no-live"],
        capture_output=True,
        text=True,
        timeout=DEMO_TIMEOUT_S,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    return out, proc.stdout


def test_the_demo_writes_an_mp4_with_one_frame_per_instant(demo_run: tuple[Path, str]) -> None:
    out, stdout = demo_run
    record = load_run(out)
    assert len(record.rows) == INSTANTS
    video = out / "animation.mp4"
    assert f"plot: {video}" in stdout
    assert "animation of 5 instants drawn in" in stdout
    frames, size = _mp4_frames(video)
    assert frames == INSTANTS
    assert size == FRAME_PX


def test_replay_animate_renders_the_recorded_run(
    demo_run: tuple[Path, str], tmp_path: Path, capsys
) -> None:
    run, _ = demo_run
    out = tmp_path / "replay"
    rc = cli_main(["replay", str(run), "--animate", "--out", str(out), "--no-progress"])
    assert rc == 0
    assert f"animation: {INSTANTS} frames at 5 fps" in capsys.readouterr().out
    assert _mp4_frames(out / "animation.mp4")[0] == INSTANTS

    gif_out = tmp_path / "gif"
    argv = ["replay", str(run), "--animate", "--animate-format", "gif", "--animate-fps", "4"]
    assert cli_main([*argv, "--out", str(gif_out), "--no-progress"]) == 0
    with Image.open(gif_out / "animation.gif") as gif:
        assert gif.n_frames == INSTANTS
        assert gif.size == FRAME_PX
        assert gif.info["duration"] == 250  # 4 instants per second
        images = []
        for k in range(gif.n_frames):
            gif.seek(k)
            images.append(np.asarray(gif.convert("RGB")))
    # each instant is its own picture (the UEs walk, the sum-rate line grows)
    assert all((a != b).any() for a, b in itertools.pairwise(images))
    # an existing animation is never overwritten
    assert cli_main([*argv, "--out", str(gif_out), "--no-progress"]) == 2


def test_frames_colour_ues_by_the_recorded_association(demo_run: tuple[Path, str]) -> None:
    run, _ = demo_run
    record = load_run(run)
    frames = frames_from_replay(replay_run(run))
    assert frames.n_frames == INSTANTS
    n_bs = frames.reported_xy_m.shape[1] + len(frames.gbs_xy_m)
    # the UEs per base station the controller recorded = the colours the animation draws
    for k in range(n_bs):
        counts = (frames.serving_bs == k).sum(axis=1)
        np.testing.assert_array_equal(counts, record.column(f"bs{k}_ues"))
    np.testing.assert_array_equal(frames.commanded_xy_m, record.positions("cmd")[:, :, :2])
    np.testing.assert_array_equal(frames.sum_rate_bps, record.column("sum_rate_bps"))


def test_without_ffmpeg_auto_falls_back_to_gif_and_mp4_is_refused(
    demo_run: tuple[Path, str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    run, _ = demo_run
    frames = frames_from_replay(replay_run(run))
    monkeypatch.setattr(animation, "find_ffmpeg", lambda: None)
    with pytest.raises(AnimationError, match="MP4 needs ffmpeg"):
        animate(frames, tmp_path, video_format="mp4")
    result = animate(frames, tmp_path)
    assert result.path == tmp_path / "animation.gif" and result.writer == "pillow"
    assert not list(tmp_path.glob(".animation*"))  # no temporary file left behind
    with Image.open(result.path) as gif:
        assert gif.n_frames == INSTANTS


def test_the_runs_tracks_legend_hides_no_uav(
    demo_run: tuple[Path, str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    record = load_run(demo_run[0])
    fig = drawn(monkeypatch, plotting.plot_run_tracks, record, tmp_path / "tracks.png")
    labels = assert_legend_outside_the_area(fig, fig.axes[0])
    assert [f"UAV {j}" for j in range(record.n_uavs)] == [x for x in labels if x.startswith("UAV")]


def test_the_demo_run_records_the_shipped_policy_it_flew(demo_run: tuple[Path, str]) -> None:
    """The default is given by name (`dqn:dqn-gain-guard`), not as a path: run.json must still
    name the bundle and its hash, and the run keeps a copy of its policy.json."""
    import hashlib

    from uavctl.commands.demo import DEFAULT_POLICY
    from uavctl.resources import resolve_policy

    out, _ = demo_run
    record = load_run(out)
    shipped = resolve_policy(DEFAULT_POLICY) / "policy.json"
    assert record.run["planner"]["spec"] == f"dqn:{DEFAULT_POLICY}"
    assert record.run["policy"]["path"] == str(shipped.parent)
    assert (
        record.run["policy"]["policy_json_sha256"]
        == hashlib.sha256(shipped.read_bytes()).hexdigest()
    )
    assert (out / "policy.json").read_bytes() == shipped.read_bytes()
