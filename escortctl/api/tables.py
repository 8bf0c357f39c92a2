"""A run's time series as tables: named columns of equal length, each with its unit.

Five tables (``--what`` of ``escortctl export``):

- ``robots``: one row per (t, robot): pose, commands, estimates and the geometry around the
  true target, named as the log's ``/escort/state`` fields (``estimate.x`` as ``estimate_x``);
- ``edges``: one row per (t, edge): the spacing in force, the error of (17), whether cut;
- ``target``: one row per t: the true target and the team's smallest gap since the previous
  frame (``min_gap``, its pair ``min_gap_i``, ``min_gap_j``);
- ``events``: one row per event (failures, first saturations, collisions);
- ``summary``: one row per criterion and robot or edge, as ``escortctl check`` judges them.

With ``units`` each column's name carries its unit (``x_m``, ``v_m_per_s``, ``t_s``): what
``escortctl export`` writes, so that a spreadsheet, MATLAB's ``readtable`` or R need no header
comment. pandas is optional (the extra ``escortctl[data]``). The tables of a run are built by
:func:`escortctl.api.runs.table`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["TABLES", "MissingExtraError", "Table", "ids_at", "make", "named", "pandas"]

#: The tables, in the order ``--what`` lists them.
TABLES = ("robots", "edges", "target", "events", "summary")

_SUFFIX = {"m": "m", "s": "s", "rad": "rad", "m/s": "m_per_s", "rad/s": "rad_per_s"}


class MissingExtraError(ImportError):
    """An optional dependency is missing; the message is one line saying what to install."""


def pandas() -> Any:
    """The pandas module, or :class:`MissingExtraError`."""
    try:
        import pandas as pd
    except ImportError:
        raise MissingExtraError("pandas is not installed; pip install 'escortctl[data]' "
                                "(pandas and pyarrow)") from None
    return pd


@dataclass(frozen=True)
class Table:
    """Columns of equal length in order, and each column's unit ('' for none)."""

    name: str  # robots | edges | target | events | summary
    columns: dict[str, np.ndarray]
    units: dict[str, str] = field(default_factory=dict)

    @property
    def rows(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def to_pandas(self) -> Any:
        """A :class:`pandas.DataFrame` of the columns; ``attrs["units"]`` holds the units."""
        frame = pandas().DataFrame(self.columns)
        frame.attrs["units"] = dict(self.units)
        return frame


def named(name: str, unit: str, units: bool) -> str:
    """A column's name, with its unit when ``units`` (``x``, ``x_m``)."""
    return f"{name}_{_SUFFIX.get(unit, unit)}" if units and unit else name


def make(name: str, spec: list[tuple[str, str, Any]], units: bool) -> Table:
    """The table ``name`` of ``spec``: (column, unit, values) in order."""
    columns = {named(n, u, units): np.asarray(v) for n, u, v in spec}
    return Table(name, columns, {named(n, u, units): u for n, u, _ in spec})


def ids_at(ids: tuple[str, ...], index: np.ndarray) -> np.ndarray:
    """Robot ids at ``index`` ('' where it is -1)."""
    named = np.array([*ids, ""], dtype=str)
    return named[np.where(index < 0, len(ids), index)]
