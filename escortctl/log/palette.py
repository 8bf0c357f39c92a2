"""One colour per robot, shared by the log's 3D scene and the plots (matplotlib's tab10)."""

from __future__ import annotations

TAB10 = (
    (0.122, 0.467, 0.706), (1.000, 0.498, 0.055), (0.173, 0.627, 0.173), (0.839, 0.153, 0.157),
    (0.580, 0.404, 0.741), (0.549, 0.337, 0.294), (0.890, 0.467, 0.761), (0.498, 0.498, 0.498),
    (0.737, 0.741, 0.133), (0.090, 0.745, 0.812),
)
TARGET = (0.0, 0.0, 0.0)
CIRCLE = (0.45, 0.45, 0.45)
#: Collision markers: pure red, brighter than tab10's red robots.
COLLISION = (1.0, 0.0, 0.0)


def robot_color(index: int) -> tuple[float, float, float]:
    """RGB in [0, 1] of the robot at ``index`` (scenario order)."""
    return TAB10[index % len(TAB10)]
