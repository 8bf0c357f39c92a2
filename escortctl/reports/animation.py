"""``escortctl animate``: the trajectories panel over time, from a log.

Robots are triangles pointing along their headings with fading trails, the target a black dot
with the desired circle of radius R around it, and each robot's estimate of the target a small
cross in the robot's colour. GIF through Pillow (which matplotlib already depends on); MP4 when
ffmpeg is on the machine.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np

from escortctl.log import palette
from escortctl.log.reader import Log

#: Frames per second of the animation, and seconds of motion each trail shows.
FPS = 20
TRAIL_SECONDS = 3.0


class AnimationError(ValueError):
    """An output the machine cannot make (e.g. MP4 without ffmpeg)."""


def frame_indices(t: np.ndarray, speed: float, fps: int = FPS) -> np.ndarray:
    """Sample index of each animation frame: ``speed`` simulated seconds per wall second."""
    times = np.arange(t[0], t[-1] + 1e-9, speed / fps)
    return np.unique(np.clip(np.searchsorted(t, times - 1e-9), 0, t.size - 1))


def plan(log: Log, output: Path, speed: float, fps: int = FPS) -> int:
    """The number of frames an animation of ``log`` will have; raise :class:`AnimationError`
    when ``output`` is not a file in an existing folder or the log has fewer than two
    samples."""
    if output.is_dir() or not output.parent.is_dir():
        raise AnimationError(f"{output}: " + ("is a directory; give a file such as case.gif"
                                              if output.is_dir()
                                              else f"{output.parent} does not exist"))
    if log.t.size < 2:
        raise AnimationError(f"{log.path}: the log holds {log.t.size} sample; an animation "
                             "needs two or more")
    return len(frame_indices(log.t, speed, fps))


def animate(log: Log, output: Path, *, speed: float = 2.0, fps: int = FPS,
            on_progress: Callable[[int, int], None] | None = None) -> Path:
    """Render the animation of ``log`` to ``output`` (.gif or .mp4)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import animation
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    suffix = output.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise AnimationError(f"{output}: the file must end in .gif or .mp4")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise AnimationError(f"{output}: MP4 needs ffmpeg, which is not on this machine; "
                             "write a .gif instead")
    radius = log.scenario().mission.radius
    indices = frame_indices(log.t, speed, fps)
    n = len(log.ids)
    colors = [palette.robot_color(k) for k in range(n)]
    points = np.concatenate([log.pose[..., :2].reshape(-1, 2), log.target,
                             log.target + radius, log.target - radius])
    low, high = points.min(axis=0), points.max(axis=0)
    margin = 0.05 * (high - low).max() + 0.5

    fig = Figure(figsize=(6.4, 6.0), dpi=80, layout="constrained")
    ax = fig.subplots()
    ax.set_xlim(low[0] - margin, high[0] + margin)
    ax.set_ylim(low[1] - margin, high[1] + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(color="0.92")
    angle = np.linspace(0, 2 * np.pi, 120)
    (circle,) = ax.plot([], [], color="0.4", linestyle=":", linewidth=1.4)
    (target_path,) = ax.plot([], [], color="k", linestyle="--", linewidth=0.8, alpha=0.5)
    (target,) = ax.plot([], [], marker="o", color="k", markersize=7, linestyle="none",
                        label="target")
    trail_length = max(2, round(TRAIL_SECONDS / max(np.median(np.diff(log.t)), 1e-9)))
    trails = [LineCollection([], linewidths=1.6) for _ in range(n)]
    for trail in trails:
        ax.add_collection(trail)
    robots = [ax.plot([], [], marker=(3, 0, 0), markersize=11, color=colors[k],
                      linestyle="none", label=rid)[0] for k, rid in enumerate(log.ids)]
    estimates = [ax.plot([], [], marker="x", markersize=6, color=colors[k],
                         linestyle="none")[0] for k in range(n)]
    clock = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", fontsize=10)
    ax.legend(loc="upper right", fontsize=7, ncols=2 if n > 6 else 1)
    ax.set_title(f"{log.metadata.get('scenario', log.path.stem)}  (x: each robot's estimate)")

    def draw(frame: int) -> list:
        k = indices[frame]
        tx, ty = log.target[k]
        circle.set_data(tx + radius * np.cos(angle), ty + radius * np.sin(angle))
        target.set_data([tx], [ty])
        target_path.set_data(log.target[: k + 1, 0], log.target[: k + 1, 1])
        start = max(0, k - trail_length)
        for r in range(n):
            x, y, theta = log.pose[k, r]
            # marker (3, 0, a) is a triangle pointing up, rotated by a degrees.
            robots[r].set_marker((3, 0, np.degrees(theta) - 90.0))
            robots[r].set_data([x], [y])
            estimates[r].set_data([log.estimate[k, r, 0]], [log.estimate[k, r, 1]])
            path = log.pose[start: k + 1, r, :2]
            segments = np.stack([path[:-1], path[1:]], axis=1) if len(path) > 1 else []
            trails[r].set_segments(segments)
            alphas = np.linspace(0.05, 1.0, max(len(path) - 1, 1))
            trails[r].set_color([(*colors[r], a) for a in alphas])
        clock.set_text(f"t = {log.t[k]:5.2f} s")
        return [circle, target, target_path, *robots, *estimates, *trails, clock]

    movie = animation.FuncAnimation(fig, draw, frames=len(indices), blit=False)
    writer = (animation.PillowWriter(fps=fps) if suffix == ".gif"
              else animation.FFMpegWriter(fps=fps))
    temporary = output.with_name(f".{output.stem}.partial{suffix}")
    try:
        movie.save(str(temporary), writer=writer,
                   progress_callback=(lambda i, total: on_progress(i + 1, total))
                   if on_progress else None)
        temporary.replace(output)
    finally:
        temporary.unlink(missing_ok=True)
    return output
