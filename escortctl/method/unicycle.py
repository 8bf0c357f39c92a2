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

import math

import numpy as np

from escortctl.method.angles import sin_over, small_cos_sin, wrap


def heading(pose: np.ndarray) -> np.ndarray:
    """(cos theta, sin theta) of poses ``(..., 3)``, component-major: ``(2, ...)``."""
    theta = pose[..., 2]
    out = np.empty((2, *theta.shape))
    np.cos(theta, out=out[0, ...])
    np.sin(theta, out=out[1, ...])
    return out


def step(pose: np.ndarray, v: np.ndarray, w: np.ndarray, dt: float,
         direction: np.ndarray | None = None) -> np.ndarray:
    """Poses ``(..., 3)`` after ``dt`` under constant commands ``v``, ``w`` (shape ``(...)``);
    ``direction`` is :func:`heading` of ``pose`` when the caller has it."""
    turn = w * dt
    half = 0.5 * turn
    cos_half, sin_half = small_cos_sin(half)
    length = v * dt * sin_over(half, sin_half)  # v dt sinc(w dt / 2), v dt at w = 0
    if direction is None:
        direction = heading(pose)
    cos_theta, sin_theta = direction
    cos_mid = cos_theta * cos_half - sin_theta * sin_half
    sin_mid = sin_theta * cos_half + cos_theta * sin_half
    # Written into one array rather than stacked (np.stack costs more than the arithmetic).
    out = np.empty_like(pose)
    np.add(pose[..., 0], length * cos_mid, out=out[..., 0])
    np.add(pose[..., 1], length * sin_mid, out=out[..., 1])
    out[..., 2] = wrap(pose[..., 2] + turn)
    return out


#: The largest turn a step resolves: beyond half a turn the sampled loop aliases (a whole turn
#: in one step looks like none, and the law sees the heading only between steps).
HALF_TURN = math.pi


def turn_per_step(rate: np.ndarray | float, w_max: float, dt: float) -> np.ndarray:
    """|w| dt as applied (|w| clipped to ``w_max``): above :data:`HALF_TURN` the exact arc is
    exact for the held command, but the step cannot resolve the motion."""
    return np.minimum(np.abs(rate), w_max) * dt
