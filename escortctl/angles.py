"""Angle helpers used everywhere: one wrapping convention, and branch-free sinc forms."""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap(angle: np.ndarray | float) -> np.ndarray:
    """Wrap angles into [-pi, pi)."""
    return np.mod(np.asarray(angle) + np.pi, TWO_PI) - np.pi


def sinc(x: np.ndarray) -> np.ndarray:
    """sin(x) / x, equal to 1 at x = 0.

    Computed as written (numpy's ``sinc`` is normalised by pi, and sin(pi (x / pi)) rounds
    differently), so that the compiled kernel, which evaluates the same expression, agrees.
    """
    x = np.asarray(x, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(x == 0.0, 1.0, np.sin(x) / x)


def one_minus_cos_over(x: np.ndarray) -> np.ndarray:
    """(1 - cos x) / x = sin(x/2) * sinc(x/2), equal to 0 at x = 0."""
    half = 0.5 * np.asarray(x)
    return np.sin(half) * sinc(half)
