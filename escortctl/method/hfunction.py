"""The spacing function h of (18)-(20).

Assumption 2 asks |h| <= h0, h(k) k >= 0 and h' > 0. Each kind is scaled so that its bound is
exactly ``gain`` = h0, so every kind satisfies the assumption by construction:

- ``tanh``: h(e) = h0 tanh(e), h'(0) = h0 (the paper's choice, h0 = 0.8);
- ``atan``: h(e) = h0 (2/pi) atan(e), h'(0) = 2 h0 / pi;
- ``algebraic``: h(e) = h0 e / sqrt(1 + e^2), h'(0) = h0.
"""

from __future__ import annotations

import numpy as np

KINDS = ("tanh", "atan", "algebraic")


def value(kind: str, gain: float, e: np.ndarray) -> np.ndarray:
    """h(e)."""
    if kind == "tanh":
        return gain * np.tanh(e)
    if kind == "atan":
        return gain * (2.0 / np.pi) * np.arctan(e)
    if kind == "algebraic":
        return gain * e / np.sqrt(1.0 + e * e)
    raise ValueError(f"unknown h kind {kind!r}")


def derivative(kind: str, gain: float, e: np.ndarray) -> np.ndarray:
    """h'(e), needed for beta-dot in (28)."""
    if kind == "tanh":
        t = np.tanh(e)  # sech^2 = 1 - tanh^2: no overflow, and h(e) computed tanh already
        return gain * (1.0 - t * t)
    if kind == "atan":
        return gain * (2.0 / np.pi) / (1.0 + e * e)
    if kind == "algebraic":
        return gain / (1.0 + e * e) ** 1.5
    raise ValueError(f"unknown h kind {kind!r}")

