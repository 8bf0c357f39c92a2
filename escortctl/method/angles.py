"""Angle helpers used everywhere: one wrapping convention, and sinc-like forms safe at 0.

The compiled kernel (:mod:`escortctl.engine.kernel`) evaluates these very expressions.
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi
#: small_cos_sin switches to the series below this |x|.
SERIES_BELOW = 1e-3


def wrap(angle: np.ndarray | float) -> np.ndarray:
    """Wrap angles into [-pi, pi).

    x - 2 pi floor((x + pi) / 2 pi), then one correction for the last-bit cases where the
    rounded quotient lands on the wrong integer. A floor is much cheaper than a float modulo
    (fmod), and the compiled kernel evaluates this very expression.
    """
    x = np.asarray(angle, dtype=float)
    wrapped = x - TWO_PI * np.floor((x + np.pi) / TWO_PI)
    return np.where(wrapped < -np.pi, wrapped + TWO_PI,
                    np.where(wrapped >= np.pi, wrapped - TWO_PI, wrapped))


def sin_over(x: np.ndarray, sin_x: np.ndarray) -> np.ndarray:
    """sin(x) / x from a given sin(x), equal to 1 at x = 0."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(x == 0.0, 1.0, sin_x / x)


def one_minus_cos_over(x: np.ndarray, sin_x: np.ndarray, cos_x: np.ndarray) -> np.ndarray:
    """(1 - cos x) / x from given sin(x) and cos(x), equal to 0 at x = 0.

    1 - cos x is sin^2 x / (1 + cos x) where cos x > 0, which keeps its precision near 0.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        one_minus_cos = np.where(cos_x > 0.0, sin_x * sin_x / (1.0 + cos_x), 1.0 - cos_x)
        return np.where(x == 0.0, 0.0, one_minus_cos / x)


def small_cos_sin(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos(x) and sin(x), by their series below |x| = 1e-3 (exact to double precision there:
    the first terms left out are below 1e-19), else by cos and sin."""
    x = np.asarray(x, dtype=float)
    x2 = x * x
    small = np.abs(x) < SERIES_BELOW
    cos_x = np.where(small, 1.0 - 0.5 * x2 * (1.0 - x2 / 12.0), np.cos(x))
    sin_x = np.where(small, x * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0)), np.sin(x))
    return cos_x, sin_x
