"""The kernel as plain Python: its numba decorators left off, in this process (issue 17).

On a machine where the kernel was never compiled, a short first run does not wait the minute
its compile takes: it runs at once while the kernel compiles in a background process
(:mod:`~escortctl.engine.warm`). For a team of a few robots (the paper's cases) it runs the
kernel's own code as plain Python (about 35 us a robot and step here, against the numpy
engine's 180-220 us a step for three: case 4 in 2.1 s instead of 3.6-4.4 s), and so gives the
compiled engine's run to the bit, log included; larger teams take numpy. That needs numba
not imported in this process, decided before :mod:`~escortctl.engine.jit` is imported:
:func:`ask`, which a first run calls once it has found, without numba, no index of the
kernel in the cache (:func:`escortctl.engine.compiled.not_compiled_yet`; a second run while
the compile goes on finds none either). No numba here.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from escortctl.problem import Problem

#: Teams of up to this many robots step quicker on the plain kernel than on numpy (about
#: 35 us a robot and step against a numpy step's 180-220 us, whatever the team's size, on the
#: AMD machine of 2026-12-17: 104 against 185 us for 3 robots, 210 against 195 for 6).
MOST_ROBOTS = 5

_asked = False


def ask() -> bool:
    """Run this process's kernel as plain Python; whether it is plain now (False when the
    engine's compiled modules are imported already, compiled: then nothing changes)."""
    global _asked
    jit = sys.modules.get("escortctl.engine.jit")
    if jit is not None:
        return bool(jit.PLAIN)
    _asked = True
    return True


def suits(problem: Problem) -> bool:
    """Whether ``problem``'s team steps quicker on the plain kernel than on numpy."""
    return problem.n <= MOST_ROBOTS


def asked() -> bool:
    """Whether :func:`ask` asked for the plain kernel (read once, by
    :mod:`~escortctl.engine.jit` as it is imported)."""
    return _asked
