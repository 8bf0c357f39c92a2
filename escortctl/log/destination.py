"""Where a log is written, and how large it may get: its temporary file beside the
destination (renamed into place as the log is finished, so a crash never leaves half a log
under the destination's name), the temporary files of runs that were killed, and the estimate
of a log's size that ``run`` checks against ``--max-log-size`` and the free space."""

from __future__ import annotations

import os
from pathlib import Path


def partial_path(destination: Path, pid: int | None = None) -> Path:
    """The temporary file a log is written to before it is renamed to ``destination``."""
    return destination.with_name(f".{destination.name}.partial-{pid or os.getpid()}")


def remove_stale_partials(destination: Path) -> list[Path]:
    """Delete temporary files left beside ``destination`` by runs that were killed (their
    process no longer exists); return what was removed."""
    removed = []
    for candidate in destination.parent.glob(f".{destination.name}.partial-*"):
        pid_text = candidate.name.rsplit("-", 1)[-1]
        if not pid_text.isdigit() or int(pid_text) == os.getpid():
            continue
        try:
            os.kill(int(pid_text), 0)
            continue  # that run is still going
        except ProcessLookupError:
            pass
        except PermissionError:
            continue
        candidate.unlink(missing_ok=True)
        removed.append(candidate)
    return removed


#: A robot's raw bytes in a frame of a team drawn robot by robot: its state, frames and
#: scene entities, then each point of its trail (which every frame resends), before zstd.
RAW_ROBOT, RAW_TRAIL_POINT = 350, 24
#: ... and a robot of a team drawn as one point cloud (above log.format.LARGE_TEAM robots),
#: compressed: its state's doubles hardly compress (77-82 B measured, bench/RESULTS.md).
LARGE_TEAM_ROBOT = 100
#: The share of its raw bytes a frame keeps through zstd grows with the frame (chunks of 1 MiB
#: hold fewer frames to match the next against: 3 robots at 50 Hz, 8 %; 100 robots at 50 Hz,
#: 275 kB a frame, 50 %) and with the time between frames (the robots have moved further: 3
#: robots at 1 Hz, 21 %). Share = raw frame / COMPRESSED_AT, within [FEWEST, MOST], FEWEST
#: rising from FEWEST_FAST to FEWEST_FAST + SLOW_EXTRA at SLOW_RATE Hz and below.
COMPRESSED_AT, MOST = 400_000, 0.65
FEWEST_FAST, SLOW_EXTRA, SLOW_RATE = 0.12, 0.15, 5.0


def estimated_size(robots: int, frames: int, log_rate: float) -> int:
    """An estimate of a log's size in bytes, above the measured sizes by at most about twice
    (tests/test_run.py compares it with logs of 3 to 1,000 robots at 1 to 50 Hz)."""
    from escortctl.log.format import LARGE_TEAM
    from escortctl.log.scene import trail_points

    if robots > LARGE_TEAM:
        return frames * (robots * LARGE_TEAM_ROBOT + 2_000)
    raw = robots * (RAW_ROBOT + RAW_TRAIL_POINT * trail_points(log_rate)[1])
    fewest = FEWEST_FAST + SLOW_EXTRA * min(1.0, SLOW_RATE / log_rate)
    share = min(MOST, max(fewest, raw / COMPRESSED_AT))
    return round(frames * (raw * share + 300))
