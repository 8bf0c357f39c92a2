"""Error types shared by every stage: one problem, located in a file, one line each.

A scenario can have many problems at once; they are collected as :class:`Issue` objects and
raised together as one :class:`ScenarioError`, so that ``validate`` can print them all.
"""

from __future__ import annotations

from dataclasses import dataclass, field

FieldPath = tuple[str | int, ...]


def format_path(path: FieldPath) -> str:
    """``("robots", 1, "theta")`` -> ``robots[1].theta``."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


@dataclass(frozen=True)
class Issue:
    """One problem in a scenario: where it is and what is wrong."""

    path: FieldPath
    message: str
    file: str = "<scenario>"
    line: int | None = None
    column: int | None = None
    warning: bool = False

    def __str__(self) -> str:
        where = self.file
        if self.line is not None:
            where += f":{self.line}:{self.column or 1}"
        kind = "warning: " if self.warning else ""
        field = f"{format_path(self.path)}: " if self.path else ""
        return f"{where}: {kind}{field}{self.message}"


@dataclass
class ScenarioError(Exception):
    """A scenario that cannot be used; ``issues`` holds every problem found."""

    issues: list[Issue] = field(default_factory=list)

    def __str__(self) -> str:
        return "\n".join(str(issue) for issue in self.issues)

    def line(self, shown: int = 3) -> str:
        """The first ``shown`` issues on one line (a report's message: ``check``, a sweep's
        row)."""
        return "; ".join(str(issue) for issue in self.issues[:shown])


class ExpressionError(ValueError):
    """An expression that is not allowed or cannot be evaluated.

    ``column`` is the 1-based column inside the expression text, when known.
    """

    def __init__(self, message: str, column: int | None = None) -> None:
        super().__init__(message)
        self.column = column
