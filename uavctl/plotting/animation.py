"""Animation of a flight: one frame per instant.

Left, the area: UEs coloured by their serving base station, each UAV's reported track (solid,
from where it stood at the start of instant 0) and its setpoints (×, dotted), a grey link from
the reported position to the setpoint of the instant (the tracking error), the GBS. Right, the
sum rate per instant up to the current one. MP4 (H.264) when an ffmpeg is found — the one
shipped by imageio-ffmpeg (`pip install 'uavctl[video]'`) or one on PATH — otherwise a GIF
written by Pillow (a matplotlib dependency).
"""

from __future__ import annotations

import functools
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uavctl.plotting.maps import GBS_MARKER, UAV_MARKER, bs_legend_handles
from uavctl.plotting.style import (
    BPS_PER_MBPS,
    SUM_RATE_LABEL,
    X_EAST_LABEL,
    Y_NORTH_LABEL,
    bs_colours,
    new_figure,
    styled,
)

if TYPE_CHECKING:
    from uavctl.replay import ReplayResult

DEFAULT_FPS = 5.0
FORMATS = ("auto", "mp4", "gif")
ANIMATION_STEM = "animation"
# 1200 × 540 px: even sides, as H.264 in yuv420p needs
FIGSIZE_IN = (12.0, 5.4)
FRAME_DPI = 100
FFMPEG_TIMEOUT_S = 300.0


class AnimationError(RuntimeError):
    pass


@dataclass
class FlightFrames:
    """Everything one animation needs, per instant t of the T completed ones."""

    title: str  # scenario and planner
    width_m: float
    height_m: float
    instants: np.ndarray  # (T,) instant numbers
    ue_xy_m: np.ndarray  # (T, U, 2)
    serving_bs: np.ndarray  # (T, U) index: UAVs 0..M−1, then GBSs
    reported_xy_m: np.ndarray  # (T, M, 2) at the end of each instant
    initial_xy_m: np.ndarray  # (M, 2) at the start of instant 0
    commanded_xy_m: np.ndarray | None  # (T, M, 2) setpoint of each instant (None: a tlog)
    gbs_xy_m: np.ndarray  # (G, 2)
    sum_rate_bps: np.ndarray  # (T,)

    @property
    def n_frames(self) -> int:
        return len(self.instants)


@dataclass
class AnimationResult:
    path: Path
    frames: int
    fps: float
    render_s: float  # drawing the frames
    encode_s: float  # the rest: figure set-up, ffmpeg / Pillow encoding, writing
    writer: str  # "ffmpeg <exe> (<codec>)" or "pillow"


def frames_from_replay(result: ReplayResult) -> FlightFrames:
    """The flown trace of a replay (`uavctl.replay.replay_run` / `replay_tlog`): its UEs, the
    serving BS the network model computes from the reported positions, and the setpoints."""
    ev = result.evaluation
    s = ev.scenario
    flown = ev.traces[0]
    commanded = None
    instants = np.arange(ev.instants)
    if result.record is not None:
        commanded = result.record.positions("cmd")[: ev.instants, :, :2]
        instants = result.record.instants[: ev.instants]
    return FlightFrames(
        title=f"{s.name}: {flown.label}",
        width_m=float(s.width_m),
        height_m=float(s.height_m),
        instants=instants,
        ue_xy_m=np.asarray(ev.trajectory[: ev.instants]),
        serving_bs=np.asarray(flown.serving_bs, dtype=np.int64),
        reported_xy_m=np.asarray(flown.uav_xy_m)[:, :, :2],
        initial_xy_m=np.asarray(ev.initial_xy_m)[:, :2],
        commanded_xy_m=commanded,
        gbs_xy_m=np.asarray(s.gbs_xy_m, dtype=float).reshape(-1, 2),
        sum_rate_bps=np.asarray(flown.sum_rate_bps, dtype=float),
    )


def find_ffmpeg() -> str | None:
    """imageio-ffmpeg's binary when that package is installed, else an ffmpeg on PATH."""
    try:
        import imageio_ffmpeg
    except ImportError:
        return shutil.which("ffmpeg")
    try:
        return str(imageio_ffmpeg.get_ffmpeg_exe())
    except RuntimeError:  # installed without a binary for this platform
        return shutil.which("ffmpeg")


class _FrameDrawer:
    """Builds the figure once, keeps an image of everything that does not change (axes, ticks,
    GBS, legend) and per instant draws only the moving artists over it (blitting): a full
    redraw per frame is several times slower."""

    def __init__(self, data: FlightFrames) -> None:
        from matplotlib.lines import Line2D
        from matplotlib.ticker import MaxNLocator

        self.data = data
        m = data.reported_xy_m.shape[1]
        g = data.gbs_xy_m.shape[0]
        self.colours = bs_colours(m + g)
        self.fig = new_figure(FIGSIZE_IN, dpi=FRAME_DPI)
        ax_map, ax_rate = self.fig.subplots(1, 2, width_ratios=[1.0, 1.25])
        ax_map.set_xlim(0, data.width_m)
        ax_map.set_ylim(0, data.height_m)
        ax_map.set_aspect("equal")
        ax_map.set_xlabel(X_EAST_LABEL)
        ax_map.set_ylabel(Y_NORTH_LABEL)
        self.ues = ax_map.scatter(
            data.ue_xy_m[0, :, 0], data.ue_xy_m[0, :, 1], s=5, c=self._ue_colours(0), zorder=1
        )
        for k, (x, y) in enumerate(data.gbs_xy_m):
            ax_map.plot(x, y, GBS_MARKER, ms=10, mfc=self.colours[m + k], mec="k", zorder=4)
        self.tracks: list[Any] = []
        self.setpoint_tracks: list[Any] = []
        self.links: list[Any] = []
        self.uavs: list[Any] = []
        self.setpoints: list[Any] = []
        for j in range(m):
            c = self.colours[j]
            self.tracks.append(ax_map.plot([], [], "-", color=c, lw=1.6, zorder=2)[0])
            self.links.append(ax_map.plot([], [], "-", color="0.35", lw=0.8, zorder=2)[0])
            if data.commanded_xy_m is not None:
                self.setpoint_tracks.append(
                    ax_map.plot([], [], ":x", color=c, ms=3, lw=0.8, alpha=0.7, zorder=2)[0]
                )
                self.setpoints.append(
                    ax_map.plot([], [], "x", color=c, ms=10, mew=2.2, zorder=5)[0]
                )
            self.uavs.append(ax_map.plot([], [], UAV_MARKER, ms=11, mfc=c, mec="k", zorder=6)[0])
        self.map_title = ax_map.set_title("")

        rate = data.sum_rate_bps / BPS_PER_MBPS
        x = data.instants
        ax_rate.set_xlim(x[0] - 0.5, x[-1] + 0.5 if len(x) > 1 else x[0] + 0.5)
        finite = rate[np.isfinite(rate)]
        lo, hi = (finite.min(), finite.max()) if finite.size else (0.0, 1.0)
        pad = max(0.05 * (hi - lo), 1.0)
        ax_rate.set_ylim(lo - pad, hi + pad)
        ax_rate.set_xlabel("instant")
        ax_rate.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax_rate.set_ylabel(SUM_RATE_LABEL)
        (self.rate_line,) = ax_rate.plot([], [], ".-", color="C0", ms=5)
        self.rate_now = ax_rate.axvline(x[0], color="0.5", lw=0.8)
        self.rate_text = ax_rate.set_title(" ")
        handles = bs_legend_handles(m, g)
        handles.append(Line2D([], [], color="0.3", lw=1.6, label="reported track"))
        if data.commanded_xy_m is not None:
            handles.append(Line2D([], [], ls=":", marker="x", color="0.3", label="setpoints"))
        self.fig.legend(handles=handles, loc="outside lower center", ncol=len(handles))
        self.fig.suptitle(data.title)
        self.animated = [
            self.ues, *self.tracks, *self.setpoint_tracks, *self.links, *self.setpoints,
            *self.uavs, self.map_title, self.rate_line, self.rate_now, self.rate_text,
        ]  # fmt: skip
        for artist in self.animated:
            artist.set_animated(True)
        canvas = self.fig.canvas
        canvas.draw()
        # the layout found for the first frame stays: frames must not jitter
        self.fig.set_layout_engine("none")
        self.background = canvas.copy_from_bbox(self.fig.bbox)
        self.width_px, self.height_px = canvas.get_width_height()

    def _ue_colours(self, t: int) -> Any:
        return self.colours[self.data.serving_bs[t]]

    def draw(self, t: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB image of instant index t."""
        d = self.data
        self.ues.set_offsets(d.ue_xy_m[t])
        self.ues.set_facecolor(self._ue_colours(t))
        for j, track in enumerate(self.tracks):
            xy = np.vstack([d.initial_xy_m[j], d.reported_xy_m[: t + 1, j]])
            track.set_data(xy[:, 0], xy[:, 1])
            x, y = d.reported_xy_m[t, j]
            self.uavs[j].set_data([x], [y])
            if d.commanded_xy_m is not None:
                cmd = d.commanded_xy_m[: t + 1, j]
                self.setpoint_tracks[j].set_data(cmd[:, 0], cmd[:, 1])
                cx, cy = d.commanded_xy_m[t, j]
                self.setpoints[j].set_data([cx], [cy])
                self.links[j].set_data([x, cx], [y, cy])
        rate = d.sum_rate_bps[: t + 1] / BPS_PER_MBPS
        self.rate_line.set_data(d.instants[: t + 1], rate)
        self.rate_now.set_xdata([d.instants[t], d.instants[t]])
        self.rate_text.set_text(
            f"sum rate at the reported positions: {rate[-1]:.0f} Mbit/s "
            f"(mean so far {np.nanmean(rate):.0f})"
        )
        title = f"instant {d.instants[t]} ({t + 1} of {d.n_frames})"
        if d.commanded_xy_m is not None:
            error_m = np.linalg.norm(d.reported_xy_m[t] - d.commanded_xy_m[t], axis=1)
            title += f"; reported ↔ setpoint up to {np.nanmax(error_m):.0f} m"
        self.map_title.set_text(title)
        canvas = self.fig.canvas
        canvas.restore_region(self.background)
        for artist in self.animated:
            artist.axes.draw_artist(artist)
        rgba = np.asarray(canvas.buffer_rgba())
        return np.ascontiguousarray(rgba[:, :, :3])


@functools.cache
def _encoders(ffmpeg: str) -> str:
    out = subprocess.run(
        [ffmpeg, "-hide_banner", "-encoders"], capture_output=True, text=True, timeout=30
    )
    return out.stdout


def _write_mp4(
    frames: Callable[[], Any], size: tuple[int, int], fps: float, ffmpeg: str, path: Path
) -> str:
    codec = "libx264" if " libx264 " in _encoders(ffmpeg) else "mpeg4"
    w, h = size
    cmd = [ffmpeg, "-hide_banner", "-loglevel", "error", "-y"]
    cmd += ["-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "-"]
    cmd += ["-an", "-c:v", codec, "-pix_fmt", "yuv420p", "-movflags", "+faststart"]
    # veryfast: ~2× quicker than the default preset, the file a little larger (flat plots)
    cmd += ["-preset", "veryfast"] if codec == "libx264" else ["-q:v", "3"]
    cmd += ["-f", "mp4", str(path)]
    # stderr to a file: a pipe nobody reads while frames are written could fill and block ffmpeg
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=err)
        assert proc.stdin is not None
        try:
            for image in frames():
                proc.stdin.write(image.tobytes())
            proc.stdin.close()
            proc.wait(timeout=FFMPEG_TIMEOUT_S)
        except BaseException:
            proc.kill()
            proc.wait()
            raise
        if proc.returncode != 0:
            err.seek(0)
            message = err.read().decode(errors="replace").strip()
            raise AnimationError(f"{ffmpeg} exited {proc.returncode}: {message}")
    return f"ffmpeg {ffmpeg} ({codec})"


def _write_gif(frames: Callable[[], Any], fps: float, path: Path) -> str:
    from PIL import Image

    images = [Image.fromarray(image) for image in frames()]
    # no frame merging or disposal tricks: one GIF frame per instant, looping
    images[0].save(
        path,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=round(1000.0 / fps),
        loop=0,
        optimize=False,
    )
    return "pillow"


def animate(
    data: FlightFrames,
    out_dir: str | Path,
    video_format: str = "auto",
    fps: float = DEFAULT_FPS,
    stem: str = ANIMATION_STEM,
) -> AnimationResult:
    """Write `out_dir/stem.mp4` (ffmpeg found, or `video_format="mp4"`) or `stem.gif`,
    atomically; refuses to overwrite an existing animation."""
    if video_format not in FORMATS:
        raise ValueError(f"video format {video_format!r}: expected one of {', '.join(FORMATS)}")
    if not fps > 0:
        raise ValueError(f"fps {fps!r}: must be > 0")
    if data.n_frames == 0:
        raise AnimationError("no completed instant to animate")
    ffmpeg = find_ffmpeg() if video_format in ("auto", "mp4") else None
    if video_format == "mp4" and ffmpeg is None:
        raise AnimationError(
            "MP4 needs ffmpeg: pip install 'uavctl[video]' (imageio-ffmpeg) or put ffmpeg on PATH"
        )
    suffix = ".mp4" if ffmpeg is not None else ".gif"
    out = Path(out_dir)
    target = out / f"{stem}{suffix}"
    if target.exists():
        raise FileExistsError(f"{target} exists: not overwriting it")
    out.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    render_s = 0.0
    with styled():
        drawer = _FrameDrawer(data)

        def frames() -> Any:
            nonlocal render_s
            for t in range(data.n_frames):
                t_draw = time.perf_counter()
                image = drawer.draw(t)
                render_s += time.perf_counter() - t_draw
                yield image

        fd, tmp_name = tempfile.mkstemp(dir=out, prefix=f".{stem}.", suffix=suffix)
        os.close(fd)
        tmp = Path(tmp_name)
        try:
            if ffmpeg is not None:
                size = (drawer.width_px, drawer.height_px)
                writer = _write_mp4(frames, size, fps, ffmpeg, tmp)
            else:
                writer = _write_gif(frames, fps, tmp)
            os.replace(tmp, target)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    total_s = time.perf_counter() - t0
    return AnimationResult(target, data.n_frames, fps, render_s, total_s - render_s, writer)


def animate_replay(
    result: ReplayResult,
    out_dir: str | Path,
    video_format: str = "auto",
    fps: float = DEFAULT_FPS,
) -> AnimationResult:
    return animate(frames_from_replay(result), out_dir, video_format, fps)


def animate_run(
    run_dir: str | Path,
    out_dir: str | Path | None = None,
    video_format: str = "auto",
    fps: float = DEFAULT_FPS,
) -> AnimationResult:
    """Animate a run directory (complete or killed); the serving BS of every UE is recomputed
    by the replay's network model from the recorded reported positions."""
    from uavctl.replay import replay_run

    result = replay_run(run_dir)
    return animate_replay(result, run_dir if out_dir is None else out_dir, video_format, fps)
