"""Presentation: the run summary, check reports (text, JSON, JUnit), baselines, plots,
comparisons and animations.

Printers return :class:`Line` lists; the command line only writes them out.
"""

import math
from typing import NamedTuple


class Line(NamedTuple):
    """One line of a command's output; ``error`` lines go to stderr, the others to stdout."""

    text: str
    error: bool = False


def quantity(value: float, unit: str) -> str:
    """A tolerance as it was most likely written: ``0.05``, or for an angle or angular rate
    given in degrees its degrees too (``0.0524 (3 deg)``, not ``0.0523599``)."""
    text = f"{value:g}"
    if unit in ("rad", "rad/s") and len(text) > 6:
        degrees = math.degrees(value)
        if abs(degrees - round(degrees, 2)) < 1e-9 * max(1.0, abs(degrees)):
            per = "deg" if unit == "rad" else "deg/s"
            return f"{value:.3g} ({round(degrees, 2):g} {per})"
    return text
