"""Presentation: the run summary, check reports (text, JSON, JUnit), baselines, plots,
comparisons and animations.

Printers return :class:`Line` lists; the command line only writes them out.
"""

from typing import NamedTuple


class Line(NamedTuple):
    """One line of a command's output; ``error`` lines go to stderr, the others to stdout."""

    text: str
    error: bool = False
