r"""The spacing function h of (18)-(20), one registry entry per kind.

Assumption 2 asks |h| <= h0, h(k) k >= 0 and h' > 0. Every kind reads ``gain`` as h0, the
least upper bound of |h|: each is an odd, increasing shape scaled so that |h(e)| tends to
``gain`` as |e| grows and never exceeds it. Every kind therefore satisfies the assumption by
construction, whatever the gain (``tests/test_hfunction.py`` checks it for every registered
kind).

:data:`REGISTRY` is the one place the kinds are declared. The scenario's ``control.h.kind``
(its pydantic ``Literal`` and so the JSON Schema), :func:`value` and :func:`derivative` (the
numpy engine) and the compiled kernel's integer codes (:mod:`escortctl.engine.twins`) are all
read from it.

How to add a kind, e.g. ``sat``, a smooth saturation h(e) = h0 e / (1 + |e|):

1. Register it here, below the others, with its value and derivative as numpy functions of
   ``(gain, e)`` and the next free kernel code::

       register(HKind("sat", value=lambda gain, e: gain * e / (1.0 + np.abs(e)),
                      derivative=lambda gain, e: gain / (1.0 + np.abs(e)) ** 2, code=3,
                      formula="h0 e / (1 + |e|)"))

   The scenario model accepts ``kind: sat`` from then on and the numpy engine runs it. Its
   name now appears in the JSON Schema and in the message for an unknown kind: rewrite
   ``schemas/scenario.schema.json`` with ``escortctl schema``, and add it to the expected line
   of ``tests/bad/71-h-kind-typo.yaml``.
2. For the compiled engine, give the kernel its scalar twin under the same code, in
   :mod:`escortctl.engine.twins`: add ``SAT`` to the line that reads the codes
   (``TANH, ATAN, ALGEBRAIC = ...``) and to ``H_CODES`` below it, and one branch to
   ``h_and_slope`` returning h and h' with the same expressions in :mod:`math` terms
   (``abs(e)`` for ``np.abs(e)``). ``tests/test_kernel_primitives.py`` then compares the
   twin with the entry on random inputs. A kind registered with ``code=None`` has no twin:
   the compiled engine declines the scenarios that use it, and ``auto`` runs them on numpy.

A code, once given, never changes: numba caches the compiled kernel on disk keyed on the
kernel's own source, so it would not notice a renumbering here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: h or h' of a kind as a function of the gain h0 and the spacing error e.
Shape = Callable[[float, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class HKind:
    """One spacing function: its name in the scenario, h(e), h'(e) and its kernel code."""

    name: str
    value: Shape  # h(e), bounded by gain = h0
    derivative: Shape  # h'(e), needed for beta-dot in (28)
    code: int | None  # the code of its scalar twin in the compiled kernel; None: numpy only
    formula: str = ""  # h(e) as the scenario format's documentation writes it


#: Every kind, by name, in the order the scenario's messages and schema list them.
REGISTRY: dict[str, HKind] = {}


def register(kind: HKind) -> HKind:
    """Add ``kind`` to :data:`REGISTRY` (before the scenario model is imported, which reads
    the names once); a name or a kernel code can be taken only once."""
    if kind.name in REGISTRY:
        raise ValueError(f"h kind {kind.name!r} is already registered")
    if kind.code is not None and kind.code in {k.code for k in REGISTRY.values()}:
        raise ValueError(f"kernel code {kind.code} of h kind {kind.name!r} is already taken")
    REGISTRY[kind.name] = kind
    return kind


def names() -> tuple[str, ...]:
    """The registered kinds, for the scenario's ``Literal``."""
    return tuple(REGISTRY)


def describe() -> str:
    """The kinds and their formulas, for the scenario field's description."""
    return "; ".join(f"{k.name}: h(e) = {k.formula}" for k in REGISTRY.values() if k.formula)


def _tanh_derivative(gain: float, e: np.ndarray) -> np.ndarray:
    t = np.tanh(e)  # sech^2 = 1 - tanh^2: no overflow, and h(e) computed tanh already
    return gain * (1.0 - t * t)


# h'(0) = h0: the paper's choice (h0 = 0.8).
register(HKind("tanh", value=lambda gain, e: gain * np.tanh(e), derivative=_tanh_derivative,
               code=0, formula="h0 tanh(e)"))
# h'(0) = 2 h0 / pi.
register(HKind("atan", value=lambda gain, e: gain * (2.0 / np.pi) * np.arctan(e),
               derivative=lambda gain, e: gain * (2.0 / np.pi) / (1.0 + e * e), code=1,
               formula="h0 (2/pi) atan(e)"))
# h'(0) = h0.
register(HKind("algebraic", value=lambda gain, e: gain * e / np.sqrt(1.0 + e * e),
               derivative=lambda gain, e: gain / (1.0 + e * e) ** 1.5, code=2,
               formula="h0 e / sqrt(1 + e^2)"))


def _kind(name: str) -> HKind:
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown h kind {name!r}") from None


def value(kind: str, gain: float, e: np.ndarray) -> np.ndarray:
    """h(e) of the kind named ``kind``."""
    return _kind(kind).value(gain, e)


def derivative(kind: str, gain: float, e: np.ndarray) -> np.ndarray:
    """h'(e) of the kind named ``kind``, needed for beta-dot in (28)."""
    return _kind(kind).derivative(gain, e)
