"""The command line's side of the terminal: lines to the right stream, progress bars, the
library's errors turned into one line on stderr and an exit code, and the process set-up.

:mod:`escortctl.cli` declares the commands and their options; these are the few mechanics they
share, so that each command is its options, one library call and the lines it gets back. Only
typer is imported here at load time (rich when a bar is shown), to keep ``escortctl --help``
fast.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from enum import EnumType, StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

import typer

if TYPE_CHECKING:
    from rich.console import Console

    from escortctl.reports import Line


def deferred_enum(name: str, members: Callable[[], Iterable[str]]) -> type[StrEnum]:
    """A StrEnum for a typer option whose members, ``members()``, are looked up only when
    typer lists them: to show that command's help or to parse the option, never for
    ``escortctl --help``. (``--engine``'s names come from the engine, which imports numpy.)
    Give the option's default as a string."""

    @functools.cache
    def listed() -> type[StrEnum]:
        return StrEnum(name, {member: member for member in members()})

    class Deferred(EnumType):
        def __iter__(cls) -> Iterator[StrEnum]:
            return iter(listed())

        def __len__(cls) -> int:
            return len(listed())

    class Choices(StrEnum, metaclass=Deferred):
        pass

    Choices.__name__ = Choices.__qualname__ = name
    return Choices


def ignore_file_size_signal() -> None:
    """Past ``ulimit -f`` the kernel sends SIGXFSZ, which kills the process mid-write; ignored,
    the write fails with EFBIG instead and is reported like a full disk."""
    import signal

    if hasattr(signal, "SIGXFSZ"):
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


def err(line: str) -> None:
    """``line`` on stderr."""
    typer.echo(line, err=True)


def fail(line: str, code: int) -> NoReturn:
    """``line`` on stderr, then exit with ``code``."""
    err(line)
    raise typer.Exit(code)


def echo(lines: Iterable[Line], console: Console | None = None) -> None:
    """Error lines to stderr, the others to stdout (through ``console`` when given)."""
    for line in lines:
        if line.error:
            err(line.text)
        elif console is not None:
            console.print(line.text, markup=False, soft_wrap=True)  # one line, for grep
        else:
            typer.echo(line.text)


@contextmanager
def exit_on(errors: type[BaseException] | tuple[type[BaseException], ...], code: int,
            line: Callable[[BaseException], str] = str) -> Iterator[None]:
    """Exit with ``code`` when one of ``errors`` is raised, with ``line(error)`` on stderr
    (the error's own one-line message by default). An exit already under way passes (typer's
    Exit is a RuntimeError)."""
    try:
        yield
    except errors as exc:
        if isinstance(exc, typer.Exit):
            raise
        fail(line(exc), code)


@contextmanager
def exit_on_issues() -> Iterator[None]:
    """Print a :class:`~escortctl.scenario.errors.ScenarioError`'s issues, one
    ``FILE:LINE:COL: field: message`` per line, and exit 1."""
    from escortctl.scenario.errors import ScenarioError

    def issues(exc: BaseException) -> str:
        return "\n".join(str(issue) for issue in getattr(exc, "issues", [exc]))

    with exit_on(ScenarioError, 1, issues):
        yield


@contextmanager
def reading_log_writing(output: Path, what: str) -> Iterator[None]:
    """Exit 2 with one line for a log that cannot be read, 1 for ``what`` that cannot be
    written to ``output``."""
    from escortctl.log.reader import LogError

    with exit_on(OSError, 1, lambda exc: cannot_write(output, what, exc)), exit_on(LogError, 2):
        yield


def cannot_write(path: Path, what: str, exc: BaseException) -> str:
    return f"{path}: cannot write {what}: {getattr(exc, 'strerror', None) or exc}"


def write_or_exit(path: Path, what: str, text: str, code: int = 2) -> None:
    """Write ``text`` to ``path``, or say why not and exit with ``code``."""
    with exit_on(OSError, code, lambda exc: cannot_write(path, what, exc)):
        path.write_text(text)


@contextmanager
def progress(label: str, total: int, show: bool, elapsed: bool = False,
             ) -> Iterator[Callable[[int], None] | None]:
    """A transient progress bar of ``total`` steps; yields ``update(done)``, or None when not
    ``show``n. The one bar of ``run``, ``sweep`` (with the elapsed time) and ``animate``."""
    if not show:
        yield None
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               *([TimeElapsedColumn()] if elapsed else []), TimeRemainingColumn()]
    with Progress(*columns, transient=True) as bar:
        task = bar.add_task(label, total=total)
        yield lambda done: bar.update(task, completed=done)
