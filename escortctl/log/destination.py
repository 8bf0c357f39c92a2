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


#: Bytes of log per robot and logged frame (zstd, full trails), rounded up from measured logs.
BYTES_PER_ROBOT_FRAME = 1400
BYTES_PER_FRAME = 2000


def estimated_size(robots: int, frames: int) -> int:
    """A generous estimate of a log's size in bytes."""
    return frames * (BYTES_PER_FRAME + robots * BYTES_PER_ROBOT_FRAME)
