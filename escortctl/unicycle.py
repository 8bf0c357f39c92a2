"""The robots: unicycles (3), x-dot = v cos(theta), y-dot = v sin(theta), theta-dot = w.

The controller is sampled every ``dt`` and its commands are held over the step, so over a step
the robot drives an arc, which has an exact solution. With theta_m = theta + w dt / 2,

    dx = v dt sinc(w dt / 2) cos(theta_m),   dy = v dt sinc(w dt / 2) sin(theta_m),

where sinc(x) = sin(x) / x. This is the closed form (v/w)(sin(theta + w dt) - sin(theta)) etc.
written without a branch for w = 0 (a straight line), where it is exact too.
"""

from __future__ import annotations

import numpy as np

from escortctl.angles import sinc, wrap


def step(pose: np.ndarray, v: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """Poses ``(..., 3)`` after ``dt`` under constant commands ``v``, ``w`` (shape ``(...)``)."""
    x, y, theta = pose[..., 0], pose[..., 1], pose[..., 2]
    turn = w * dt
    mid = theta + 0.5 * turn
    length = v * dt * sinc(0.5 * turn)
    return np.stack([x + length * np.cos(mid), y + length * np.sin(mid), wrap(theta + turn)],
                    axis=-1)

