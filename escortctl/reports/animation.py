"""``escortctl animate``: the trajectories panel over time, from a log.

Robots are triangles pointing along their headings with fading trails (grey once failed), the
target a black dot with the desired circle of radius R around it, and each robot's estimate of
the target a small cross in the robot's colour.

The figure is drawn once (axes, grid, legend, title) and each frame only redraws what moves
(matplotlib's blitting: restore the background, draw the moving artists), and frames are
written as they are made: a GIF through :class:`GifStream` (each frame quantised to one
palette and only the rectangle that changed encoded, with Pillow's GIF encoder), an MP4 piped
to ffmpeg when it is on the machine. Memory stays flat whatever the length; ``bench/animate.py``
measures it.
"""

from __future__ import annotations

import itertools
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

from escortctl.log import palette
from escortctl.log.reader import Log

#: Frames per second of the animation, and seconds of motion each trail shows.
FPS = 20
TRAIL_SECONDS = 3.0
#: Pieces of a trail, each one step more opaque than the one behind it.
TRAIL_PIECES = 12
#: The frame: 6.4 x 6.0 in at 80 dpi (512 x 480 px).
SIZE = (6.4, 6.0)
DPI = 80
FOLDER = Path("runs")


class AnimationError(ValueError):
    """An output the machine cannot make (e.g. MP4 without ffmpeg)."""


def default_output(log: Path) -> Path:
    """Where ``escortctl animate LOG`` writes without ``-o``: ``runs/<log name>.gif``."""
    return FOLDER / f"{log.stem}.gif"


def frame_indices(t: np.ndarray, speed: float, fps: int = FPS) -> np.ndarray:
    """Sample index of each animation frame: ``speed`` simulated seconds per wall second."""
    times = np.arange(t[0], t[-1] + 1e-9, speed / fps)
    return np.unique(np.clip(np.searchsorted(t, times - 1e-9), 0, t.size - 1))


def plan(log: Log, output: Path, speed: float, fps: int = FPS, make_folder: bool = False,
         ) -> int:
    """The number of frames an animation of ``log`` will have; raise :class:`AnimationError`
    when ``output`` is not a file in an existing folder (``make_folder``: the folder is
    created, as for the default output) or the log has fewer than two samples."""
    if make_folder and not output.parent.exists():
        try:
            output.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise AnimationError(f"{output.parent}: cannot create the folder: "
                                 f"{exc.strerror or exc}") from None
    if output.is_dir() or not output.parent.is_dir():
        raise AnimationError(f"{output}: " + ("is a directory; give a file such as case.gif"
                                              if output.is_dir()
                                              else f"{output.parent} does not exist"))
    if log.t.size < 2:
        raise AnimationError(f"{log.path}: the log holds {log.t.size} sample; an animation "
                             "needs two or more")
    return len(frame_indices(log.t, speed, fps))


def gif_palette(samples: list[np.ndarray]) -> Any:
    """A 256-colour palette (a Pillow "P" image) for every frame, from a few sample frames
    (H, W, 4): the background's colours and those of the trails as they fade."""
    from PIL import Image

    stacked = np.concatenate([np.asarray(frame)[..., :3] for frame in samples], axis=0)
    found = Image.fromarray(np.ascontiguousarray(stacked)).quantize(
        256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    height, width = samples[0].shape[:2]
    frame = Image.new("P", (width, height))  # the GIF's canvas is a frame's size
    frame.putpalette(found.getpalette() or [])
    return frame


class GifStream:
    """A looping GIF written frame by frame: one palette (:func:`gif_palette`) for every
    frame, and of each frame only the rectangle that differs from the previous one."""

    def __init__(self, handle: IO[bytes], fps: int, palette: Any) -> None:
        from PIL import GifImagePlugin

        self.handle = handle
        self.duration = round(1000 / fps)  # ms, stored in hundredths of a second
        self.palette = palette
        self.previous: np.ndarray | None = None
        header, _ = GifImagePlugin.getheader(palette, info={"loop": 0, "duration": 1})
        handle.write(b"".join(header))

    def add(self, rgba: np.ndarray) -> None:
        """Append one frame, an (H, W, 4) uint8 array."""
        from PIL import GifImagePlugin, Image

        image = Image.fromarray(np.ascontiguousarray(rgba[..., :3]))
        indexed = np.asarray(image.quantize(palette=self.palette, dither=Image.Dither.NONE))
        box = (0, 0, indexed.shape[1], indexed.shape[0])
        if self.previous is not None:
            changed = indexed != self.previous
            rows, cols = np.flatnonzero(changed.any(axis=1)), np.flatnonzero(changed.any(axis=0))
            box = ((int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1)
                   if rows.size else (0, 0, 1, 1))
        self.previous = indexed
        part = Image.fromarray(np.ascontiguousarray(indexed[box[1]:box[3], box[0]:box[2]]),
                               mode="P")
        part.putpalette(self.palette.getpalette())
        # disposal 1: each frame is drawn over the previous one (only what changed is sent).
        self.handle.write(b"".join(GifImagePlugin.getdata(part, offset=box[:2],
                                                          duration=self.duration, disposal=1)))

    def close(self) -> None:
        self.handle.write(b";")  # the trailer


class Mp4Stream:
    """Raw RGBA frames piped to ffmpeg (H.264, yuv420p)."""

    def __init__(self, path: Path, fps: int, size: tuple[int, int]) -> None:
        self.process = subprocess.Popen(
            [shutil.which("ffmpeg") or "ffmpeg", "-v", "error", "-y", "-f", "rawvideo",
             "-pix_fmt", "rgba", "-s", f"{size[0]}x{size[1]}", "-r", str(fps), "-i", "-",
             "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p", "-vcodec",
             "libx264", "-f", "mp4", str(path)], stdin=subprocess.PIPE,
            stderr=subprocess.PIPE)

    def add(self, rgba: np.ndarray) -> None:
        assert self.process.stdin is not None
        self.process.stdin.write(np.ascontiguousarray(rgba).tobytes())

    def close(self) -> None:
        assert self.process.stdin is not None
        self.process.stdin.close()
        error = self.process.stderr.read().decode(errors="replace") if self.process.stderr else ""
        if self.process.wait() != 0:
            raise AnimationError(f"ffmpeg failed: {error.strip().splitlines()[-1:]}")


class Scene:
    """The figure of an animation: a background drawn once, and the artists that move."""

    def __init__(self, log: Log) -> None:
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure

        from escortctl.reports import figure

        self.log = log
        self.radius = log.scenario().mission.radius
        n = len(log.ids)
        self.colors = [palette.robot_color(k) for k in range(n)]
        points = np.concatenate([log.pose[..., :2].reshape(-1, 2), log.target,
                                 log.target + self.radius, log.target - self.radius])
        low, high = points.min(axis=0), points.max(axis=0)
        margin = 0.05 * (high - low).max() + 0.5
        self.fig = Figure(figsize=SIZE, dpi=DPI, layout="constrained")
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.ax = self.fig.subplots()
        ax.set_xlim(low[0] - margin, high[0] + margin)
        ax.set_ylim(low[1] - margin, high[1] + margin)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(color="0.92")
        self.angle = np.linspace(0, 2 * np.pi, 120)
        (self.circle,) = ax.plot([], [], color="0.4", linestyle=":", linewidth=1.4)
        (self.target_path,) = ax.plot([], [], color="k", linestyle="--", linewidth=0.8,
                                      alpha=0.5)
        (self.target,) = ax.plot([], [], marker="o", color="k", markersize=7,
                                 linestyle="none", label="target")
        self.trail_length = max(2, round(TRAIL_SECONDS / max(np.median(np.diff(log.t)), 1e-9)))
        self.trails = LineCollection([], linewidths=1.6)
        ax.add_collection(self.trails)
        self.robots = [ax.plot([], [], marker=(3, 0, 0), markersize=11, color=self.colors[k],
                               linestyle="none", label=figure.robot_label(k, rid, n))[0]
                       for k, rid in enumerate(log.ids)]
        self.estimates = [ax.plot([], [], marker="x", markersize=6, color=self.colors[k],
                                  linestyle="none")[0] for k in range(n)]
        self.clock = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", fontsize=10)
        ax.legend(loc="upper right", fontsize=7,
                  ncols=2 if 6 < n <= figure.MAX_NAMED_ROBOTS else 1)
        ax.set_title(f"{log.metadata.get('scenario', log.path.stem)} "
                     "(x: each robot's estimate)")
        self.moving = [self.circle, self.target_path, self.target, self.trails, *self.robots,
                       *self.estimates, self.clock]
        for artist in self.moving:
            artist.set_animated(True)
        self.canvas.draw()  # the background, once (the animated artists are left out)
        self.background = self.canvas.copy_from_bbox(self.fig.bbox)

    @property
    def size(self) -> tuple[int, int]:
        width, height = self.canvas.get_width_height()
        return int(width), int(height)

    def frame(self, k: int) -> np.ndarray:
        """The image at sample ``k``, (H, W, 4) uint8 (a view of the canvas: copy to keep)."""
        log, n = self.log, len(self.log.ids)
        tx, ty = log.target[k]
        self.circle.set_data(tx + self.radius * np.cos(self.angle),
                             ty + self.radius * np.sin(self.angle))
        self.target.set_data([tx], [ty])
        self.target_path.set_data(log.target[: k + 1, 0], log.target[: k + 1, 1])
        start = max(0, k - self.trail_length)
        active = log.active[k] if log.active is not None else np.ones(n, bool)
        segments, colors = [], []
        for r in range(n):
            x, y, theta = log.pose[k, r]
            color = self.colors[r] if active[r] else (0.6, 0.6, 0.6)
            # marker (3, 0, a) is a triangle pointing up, rotated by a degrees.
            self.robots[r].set_marker((3, 0, np.degrees(theta) - 90.0))
            self.robots[r].set_data([x], [y])
            self.robots[r].set_color(color)
            self.estimates[r].set_data([log.estimate[k, r, 0]], [log.estimate[k, r, 1]])
            self.estimates[r].set_visible(bool(active[r]))
            path = log.pose[start: k + 1, r, :2]
            if active[r] and len(path) > 1:  # a failed robot's trail stops
                # A few pieces of the trail, each a polyline, fading towards its tail.
                cuts = np.unique(np.linspace(0, len(path) - 1, TRAIL_PIECES + 1).astype(int))
                for piece, (a, b) in enumerate(itertools.pairwise(cuts.tolist())):
                    segments.append(path[a: b + 1])
                    colors.append((*color, (piece + 1) / (len(cuts) - 1)))
        self.trails.set_segments(segments)
        self.trails.set_color(colors or [(0, 0, 0, 0)])
        self.clock.set_text(f"t = {log.t[k]:5.2f} s")
        self.canvas.restore_region(self.background)
        for artist in self.moving:
            self.ax.draw_artist(artist)
        return np.asarray(self.canvas.buffer_rgba())


def _write(scene: Scene, indices: np.ndarray, stream: GifStream | Mp4Stream,
           on_progress: Callable[[int, int], None] | None) -> None:
    for done, k in enumerate(indices, start=1):
        stream.add(scene.frame(int(k)))
        if on_progress is not None:
            on_progress(done, len(indices))
    stream.close()


def check_output(output: Path) -> None:
    """Raise :class:`escortctl.files.UsageError` when ``output`` is not a .gif or .mp4 name."""
    if output.suffix.lower() not in (".gif", ".mp4"):
        from escortctl import files

        raise files.UsageError(f"-o {output}: the file must end in .gif or .mp4")


def animate(log: Log, output: Path, *, speed: float = 2.0, fps: int = FPS,
            on_progress: Callable[[int, int], None] | None = None) -> Path:
    """Render the animation of ``log`` to ``output`` (.gif, or .mp4 with ffmpeg), through a
    hidden temporary file renamed into place when complete."""
    suffix = output.suffix.lower()
    check_output(output)
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise AnimationError(f"{output}: MP4 needs ffmpeg, which is not on this machine; "
                             "write a .gif instead")
    indices = frame_indices(log.t, speed, fps)
    scene = Scene(log)
    temporary = output.with_name(f".{output.stem}.partial{suffix}")
    try:
        if suffix == ".gif":
            samples = [scene.frame(int(k)).copy() for k in indices[:: max(1, len(indices) // 4)]]
            with temporary.open("wb") as handle:
                _write(scene, indices, GifStream(handle, fps, gif_palette(samples)), on_progress)
        else:
            _write(scene, indices, Mp4Stream(temporary, fps, scene.size), on_progress)
        temporary.replace(output)
    finally:
        temporary.unlink(missing_ok=True)
    return output
