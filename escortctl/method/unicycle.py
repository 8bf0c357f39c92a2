"""The robots: unicycles (3), x-dot = v cos(theta), y-dot = v sin(theta), theta-dot = w.

The controller is sampled every ``dt`` and its commands are held over the step, so over a step
the robot drives an arc, which has an exact solution. With theta_m = theta + w dt / 2,

    dx = v dt sinc(w dt / 2) cos(theta_m),   dy = v dt sinc(w dt / 2) sin(theta_m),

where sinc(x) = sin(x) / x. This is the closed form (v/w)(sin(theta + w dt) - sin(theta)) etc.
written without a branch for w = 0 (a straight line), where it is exact too.

cos(theta_m) and sin(theta_m) are formed from cos(theta), sin(theta) and those of the half
turn w dt / 2, which is almost always below 1e-3 so that its series is exact
(:func:`~escortctl.method.angles.small_cos_sin`): the controller needs cos(theta) and sin(theta)
anyway, and the compiled kernel shares them.
"""

from __future__ import annotations

import numpy as np

from escortctl.method.angles import small_cos_sin, wrap


def step(pose: np.ndarray, v: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """Poses ``(..., 3)`` after ``dt`` under constant commands ``v``, ``w`` (shape ``(...)``)."""
    x, y, theta = pose[..., 0], pose[..., 1], pose[..., 2]
    turn = w * dt
    half = 0.5 * turn
    cos_half, sin_half = small_cos_sin(half)
    with np.errstate(invalid="ignore", divide="ignore"):
        sinc_half = np.where(half == 0.0, 1.0, sin_half / half)
    length = v * dt * sinc_half
    cos_theta, sin_theta = np.cos(theta), np.sin(theta)
    cos_mid = cos_theta * cos_half - sin_theta * sin_half
    sin_mid = sin_theta * cos_half + cos_theta * sin_half
    return np.stack([x + length * cos_mid, y + length * sin_mid, wrap(theta + turn)], axis=-1)
