"""Angle helpers used everywhere: one wrapping convention, and sinc-like forms safe at 0.

The compiled kernel (:mod:`escortctl.engine.kernel`) evaluates these very expressions.
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi
_PI, _TWO_PI = np.array(np.pi), np.array(TWO_PI)  # as arrays, for wrap
_AS_THEY_ARE = 3.0  # wrap returns angles all below this as they are
#: small_cos_sin switches to the series below this |x|.
SERIES_BELOW = 1e-3


def wrap(angle: np.ndarray | float) -> np.ndarray:
    """Wrap angles into [-pi, pi).

    x - 2 pi floor((x + pi) / 2 pi), then one correction for the last-bit cases where the
    rounded quotient lands on the wrong integer. A floor is much cheaper than a float modulo
    (fmod), and the compiled kernel evaluates this very expression.

    The numpy engine wraps a few angles per step, where the cost of a numpy call, not its
    arithmetic, is the cost. So angles all within |x| < 3 are returned as they are: there the
    floor is 0 and the expression gives x itself, exactly (x - 0.0 is x; 3 keeps (x + pi) /
    2 pi clear of 1 by far more than a rounding). Else the constants are arrays already (a
    Python float is converted on every call), and the corrections, which are rare, are made
    only when an angle may need one. The largest |x| is found by argmax, cheaper than max; a
    NaN counts as largest, so it takes the full expression, as before.
    """
    x = np.asarray(angle, dtype=float)
    size = np.abs(x)
    if size.size == 0 or size.flat[size.argmax()] < _AS_THEY_ARE:
        return x.copy() if x is angle else x  # a new array, as the expression's
    wrapped = x - _TWO_PI * np.floor((x + _PI) / _TWO_PI)
    size = np.abs(wrapped)
    if size.flat[size.argmax()] < np.pi:
        return np.asarray(wrapped)
    return np.where(wrapped < -np.pi, wrapped + TWO_PI,
                    np.where(wrapped >= np.pi, wrapped - TWO_PI, wrapped))


def sin_over(x: np.ndarray, sin_x: np.ndarray) -> np.ndarray:
    """sin(x) / x from a given sin(x), equal to 1 at x = 0.

    The plain quotient when no x is 0 (the usual case: one count instead of a masked form);
    else the quotient with 1 where x = 0.
    """
    x = np.asarray(x, dtype=float)
    if np.count_nonzero(x) == x.size:
        return np.asarray(sin_x / x)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(x == 0.0, 1.0, sin_x / x)


def one_minus_cos_over(x: np.ndarray, sin_x: np.ndarray, cos_x: np.ndarray) -> np.ndarray:
    """(1 - cos x) / x from given sin(x) and cos(x), equal to 0 at x = 0.

    1 - cos x is sin^2 x / (1 + cos x) where cos x > 0, which keeps its precision near 0. As
    in :func:`sin_over`, the plain form when it holds everywhere (no x is 0, every cos x > 0),
    else the masked one: the same values either way.
    """
    x = np.asarray(x, dtype=float)
    if np.count_nonzero(x) == x.size and np.count_nonzero(cos_x > 0.0) == x.size:
        return np.asarray(sin_x * sin_x / (1.0 + cos_x) / x)
    with np.errstate(invalid="ignore", divide="ignore"):
        one_minus_cos = np.where(cos_x > 0.0, sin_x * sin_x / (1.0 + cos_x), 1.0 - cos_x)
        return np.where(x == 0.0, 0.0, one_minus_cos / x)


def small_cos_sin(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos(x) and sin(x), by their series below |x| = 1e-3 (exact to double precision there:
    the first terms left out are below 1e-19), else by cos and sin. Each form is evaluated
    only when some x needs it."""
    x = np.asarray(x, dtype=float)
    small = np.abs(x) < SERIES_BELOW
    count = np.count_nonzero(small)
    if count == 0:
        return np.cos(x), np.sin(x)
    x2 = x * x
    cos_x = 1.0 - 0.5 * x2 * (1.0 - x2 / 12.0)
    sin_x = x * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0))
    if count == x.size:
        return np.asarray(cos_x), np.asarray(sin_x)
    return np.where(small, cos_x, np.cos(x)), np.where(small, sin_x, np.sin(x))
