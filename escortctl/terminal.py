"""The command line's side of the terminal: lines to the right stream, progress bars, the
library's errors turned into one line on stderr and an exit code (the process's own set-up
and end are :mod:`escortctl.process`'s).

Every usage error is one line, ``escortctl COMMAND: OPTION: what is wrong (what is
accepted)``, exit 2: click's own (an unknown option, a missing argument, a value of the wrong
type) through :class:`OneLineUsage`, the app's group, and the library's through
:func:`usage`. SIGTERM is handled like Ctrl-C in every command (:mod:`escortctl.interrupts`),
and exits 143 where Ctrl-C exits 130.

:mod:`escortctl.cli` declares the commands and their options; these are the few mechanics they
share, so that each command is its options, one library call and the lines it gets back. Only
typer is imported here at load time (rich when a bar is shown), to keep ``escortctl --help``
fast.
"""

from __future__ import annotations

import functools
import inspect
import sys
import typing
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from enum import EnumType, StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, NoReturn

import typer
from typer.core import TyperGroup

from escortctl import files, interrupts

try:  # typer >= 0.20 carries its own copy of click
    from typer._click import exceptions as click_errors
    from typer._click.globals import get_current_context
except ImportError:  # pragma: no cover - older typer on click
    from click import exceptions as click_errors  # type: ignore[no-redef]
    from click import get_current_context  # type: ignore[no-redef]

if TYPE_CHECKING:
    from rich.console import Console

    from escortctl.reports import Line
    from escortctl.reports.figure import FigureOptions  # noqa: F401 (cli's figure parameters)
    from escortctl.scenario import LoadedScenario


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


class OneLineUsage(TyperGroup):
    """The app's group: a usage error anywhere (click's parsing or a callback) is one line on
    stderr and exit 2, instead of typer's boxed usage text; under SIGTERM the command ends as
    under Ctrl-C (:mod:`escortctl.interrupts`) and exits 143."""

    #: The (name, command) being parsed: the parser's errors carry no context.
    resolved: tuple[str, Any] | None = None

    def resolve_command(self, ctx: Any, args: list[str]) -> Any:
        name, command, rest = super().resolve_command(ctx, args)
        self.resolved = (name, command) if command is not None else None
        return name, command, rest

    def main(self, args: Sequence[str] | None = None, prog_name: str | None = None,
             complete_var: str | None = None, standalone_mode: bool = True,
             **extra: Any) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, False, **extra)
        with interrupts.sigterm_as_interrupt():
            try:
                code = super().main(args, prog_name, complete_var, False, **extra)
            except click_errors.NoArgsIsHelpError as exc:  # bare `escortctl`: the help
                if exc.message:
                    exc.show()
                code = 2
            except click_errors.UsageError as exc:
                err(usage_line(exc, self.resolved))
                code = 2
            except click_errors.ClickException as exc:
                exc.show()
                code = exc.exit_code
            except typer.Abort:
                err("Aborted!")
                code = 1
            if code == 130 and interrupts.received_sigterm():
                code = 143
        sys.exit(code if isinstance(code, int) else 0)


def only_the_command(app: typer.Typer, args: Sequence[str]) -> typer.Typer:
    """``app`` with only the command that ``args`` start with (``validate`` of ``escortctl
    validate case-4.yaml``), for a process that runs that one command.

    typer builds the click command of every command of the app at each invocation, reading
    each function's signature and annotations: 11-14 ms of every command on the AMD machine of
    ``docs/performance.md``, for the ten commands the process does not run. The command's
    parsing, help and errors are the same either way (its usage line names only itself). The
    whole app when ``args`` do not start with the name of one of its commands (``--help``,
    ``--version``, a misspelt command, whose error suggests the others) or when the shell asks
    for completions (which list them).
    """
    import copy
    import os

    word = args[0] if args else ""
    commands = [command for command in app.registered_commands if command.name == word]
    completing = any(name.startswith("_") and name.endswith("_COMPLETE") for name in os.environ)
    if len(commands) != 1 or completing:
        return app
    one = copy.copy(app)  # (the module's app keeps every command)
    one.registered_commands = commands
    return one


def _command(ctx: Any) -> str:
    """``escortctl`` or ``escortctl run``, whatever the program was called."""
    name = getattr(ctx, "info_name", None) if getattr(ctx, "parent", None) else None
    return "escortctl" + (f" {name}" if name else "")


def _lower(text: str) -> str:
    text = text.rstrip(".").removeprefix("Value error, ")
    return text[:1].lower() + text[1:]


#: Pydantic's words for a value of the wrong type (typer >= 0.20 converts with pydantic).
_EXPECTED = {"int_parsing": "expected a whole number", "int_from_float": "expected a whole "
             "number", "float_parsing": "expected a number", "bool_parsing": "expected true or "
             "false", "finite_number": "expected a finite number"}
_SIGNS = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<",
          "less_than_equal": "<="}


def _bad_value(exc: Any) -> str:
    """``VALUE: what is wrong`` of a BadParameter."""
    errors = getattr(exc.__cause__, "errors", None)
    first = errors()[0] if callable(errors) and errors() else None
    if first is None:
        return _lower(exc.message)
    kind, bounds = first.get("type", ""), first.get("ctx") or {}
    if kind in _SIGNS and bounds:
        what = f"must be {_SIGNS[kind]} {next(iter(bounds.values()))}"
    else:
        what = _EXPECTED.get(kind) or _lower(str(first.get("msg", exc.message)))
    return f"{first.get('input')}: {what}"


def _option(param: Any) -> str:
    opts = getattr(param, "opts", None) or []
    if opts and str(opts[0]).startswith("-"):
        return "/".join(sorted(opts, key=len))
    return str(getattr(param, "name", "") or "").upper().rstrip("_")


def usage_line(exc: Any, resolved: tuple[str, Any] | None = None) -> str:
    """The one line of a click usage error: command, option, what is wrong, what is
    accepted. ``resolved`` is the command being parsed, for errors without a context."""
    ctx = exc.ctx
    where = _command(ctx)
    params = list(ctx.command.params) if ctx is not None else []
    if ctx is None and resolved is not None:
        where, params = f"escortctl {resolved[0]}", list(resolved[1].params)
    if isinstance(exc, click_errors.NoSuchOption):
        known = sorted({o for p in params for o in p.opts if o.startswith("--")})
        hint = (f"did you mean {', '.join(sorted(exc.possibilities))}? " if exc.possibilities
                else "")
        return (f"{where}: {exc.option_name}: no such option; {hint}the options are "
                f"{', '.join(known)} (see {where} -h)")
    if isinstance(exc, click_errors.MissingParameter):
        param = exc.param
        what = "argument" if getattr(param, "param_type_name", "") == "argument" else "option"
        help_text = (getattr(param, "help", None) or "").rstrip(".")
        return (f"{where}: missing {what} {_option(param)}"
                + (f": {help_text[0].lower()}{help_text[1:]}" if help_text else ""))
    if isinstance(exc, click_errors.BadParameter):
        return f"{where}: {_option(exc.param) if exc.param else 'a value'} {_bad_value(exc)}"
    if isinstance(exc, click_errors.BadOptionUsage):
        param = next((p for p in params if exc.option_name in p.opts), None)
        help_text = (getattr(param, "help", None) or "").rstrip(".")
        needs = "needs a value" if "requires" in exc.message else exc.message.rstrip(".")
        return (f"{where}: {exc.option_name}: {needs}"
                + (f" ({help_text[0].lower()}{help_text[1:]})" if help_text else ""))
    message = exc.format_message().rstrip(".")
    if message.startswith("No such command") and ctx is not None:
        names = ", ".join(ctx.command.list_commands(ctx))
        return f"{where}: {message[0].lower()}{message[1:]}; the commands are {names}"
    if message.startswith("Got unexpected extra argument"):
        extra = message.rsplit("(", 1)[-1].rstrip(")")
        return f"{where}: unexpected extra argument {extra} (see {where} -h)"
    return f"{where}: {message[0].lower()}{message[1:]}"


def usage(problem: BaseException | str) -> str:
    """A usage error of the library (``--set x``, ``--max-log-size lots``) as the one line of
    the command being run: ``escortctl run: --set x: ...``."""
    return f"{_command(get_current_context(silent=True))}: {problem}"


def check_settings(settings: list[str] | None) -> list[str]:
    """The ``--set`` callback: PATH=VALUE with a dotted PATH of non-empty parts, else a usage
    error (click prints it as one line)."""
    for text in settings or []:
        path = text.split("=", 1)[0].strip()
        if "=" not in text or not path or any(not part for part in path.split(".")):
            raise typer.BadParameter(f"{text}: expected PATH=VALUE with a dotted path, e.g. "
                                     "control.k1=4")
    return list(settings or [])


def ascii_out() -> bool:
    """Whether stdout cannot encode text beyond ASCII (``PYTHONIOENCODING=ascii``, an old
    ``LANG``): ``show`` then writes YAML's own escapes, which read back as the same text."""
    try:
        "\u00fc\U0001f680".encode(sys.stdout.encoding or "ascii")
    except (UnicodeEncodeError, LookupError):
        return True
    return False


def err(line: str) -> None:
    """``line`` on stderr, through ``sys.stderr`` as it stands: while a progress bar draws,
    rich stands in for it and prints the line above the bar. (click's ``echo`` writes to the
    stream's buffer beneath rich: a first run's notice was glued onto the bar, then drawn
    over.) Nothing when there is no stderr (closed: Python makes it None)."""
    if sys.stderr is not None:
        sys.stderr.write(line + "\n")
        sys.stderr.flush()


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


def load_or_exit(scenario: Path, settings: list[str] | None, allow: bool, warn: bool = False,
                 ) -> LoadedScenario:
    """The validated scenario (its warnings on stderr with ``warn``), or its problems one per
    line and exit 1."""
    from escortctl.scenario import load

    with exit_on_issues():
        loaded = load(scenario, settings or [], allow_assumption_violations=allow)
    for warning in loaded.warnings if warn else []:
        err(str(warning))
    return loaded


def panels_or_exit(panels: list[str] | None, fmt: str) -> tuple[str, ...]:
    """The panels and format of ``plot`` and ``compare``, or a usage error."""
    from escortctl.reports import plot

    with exit_on(ValueError, 2, usage):
        return plot.choose_panels(panels, fmt)


@contextmanager
def reading_log_writing(output: Path, what: str) -> Iterator[None]:
    """Exit 2 with one line for a log that cannot be read or a figure option that does not
    fit it (a window outside the log), 1 for ``what`` that cannot be written to ``output``."""
    from escortctl.log.reader import LogError
    from escortctl.reports.figure import FigureError

    with (exit_on(OSError, 1, lambda exc: cannot_write(output, what, exc)), exit_on(LogError, 2),
          exit_on(FigureError, 2, usage)):
        yield


def cannot_write(path: Path, what: str, exc: BaseException) -> str:
    return f"{path}: cannot write {what}: {getattr(exc, 'strerror', None) or exc}"


def write_or_exit(path: Path, what: str, text: str, code: int = 2) -> None:
    """Write ``text`` to ``path`` (whole or not at all: :func:`escortctl.files.write_atomic`),
    or say why not and exit with ``code``."""
    with exit_on(OSError, code, lambda exc: cannot_write(path, what, exc)):
        files.write_atomic(path, text)


def distinct(inputs: Iterable[tuple[str, Path]], outputs: Iterable[tuple[str, Path | None]],
             ) -> None:
    """Exit 2 with one line when an output is the same file as an input or another output
    (:func:`escortctl.files.refuse_same_files`); outputs that are None are not written."""
    with usage_errors():
        files.refuse_same_files(inputs, [(w, p) for w, p in outputs if p is not None])


@contextmanager
def usage_errors() -> Iterator[None]:
    """Exit 2 with the command's one line on a usage error of the library
    (:class:`escortctl.files.UsageError`)."""
    with exit_on(files.UsageError, 2, usage):
        yield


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
    # On stderr, as the notices said beside it are: rich prints them above the bar, through
    # the bar's console (on stdout, they reached a terminal though stderr went to a file).
    from rich.console import Console

    with Progress(*columns, console=Console(stderr=True), transient=True,
                  redirect_stdout=False) as bar:
        task = bar.add_task(label, total=total)
        yield lambda done: bar.update(task, completed=done)


#: The image format and the panels of ``plot`` and ``compare``.
FormatOption = Annotated[str, typer.Option("--format", metavar="png|svg|pdf",
                                           help="png, svg or pdf.")]
PanelsOption = Annotated[list[str] | None, typer.Option(
    "--panels", metavar="PANEL", help="A panel to draw, given once per panel (--panels radius "
    "--panels spacing): trajectories, radius, angular-velocity, spacing, estimation, "
    "separation, inputs, sheet. Default: all.")]
#: The options every figure of ``plot`` and ``compare`` takes (:func:`figure_options`); their
#: names are those of :func:`escortctl.reports.figure.options`.
FIGURE_OPTIONS = (
    ("window", Annotated[str | None, typer.Option(
        "--window", metavar="T0:T1", help="Draw only the samples from T0 to T1 (s) on every "
        "panel, e.g. 0:10 (T0: or :T1 for an open end).")], None),
    ("snapshots", Annotated[str | None, typer.Option(
        "--snapshots", metavar="T,T,...", help="Draw the formation at these times (s) on the "
        "trajectories panel: robots as oriented triangles, the target and the desired circle, "
        "labelled with t; e.g. 0,5,20.")], None),
    ("size", Annotated[str | None, typer.Option(
        "--size", metavar="W,H", help="Each panel's size in inches, e.g. 3.5,2.6 (default: "
        "each panel's own; the sheet is its grid of them).")], None),
    ("dpi", Annotated[float, typer.Option("--dpi", help="Resolution of PNG images.")], 120.0),
    ("font_size", Annotated[float | None, typer.Option(
        "--font-size", help="Base font size in points (legends and notes scale with it).")],
     None),
    ("style", Annotated[str | None, typer.Option(
        "--style", help="A matplotlib style sheet: a name (e.g. seaborn-v0_8-paper, "
        "grayscale) or a .mplstyle file.")], None),
)


def figure_options(command: Callable[..., Any]) -> Callable[..., Any]:
    """Give a typer command the options of :data:`FIGURE_OPTIONS` in place of its parameter
    ``figure``, which receives them as one :class:`escortctl.reports.figure.FigureOptions` (a
    bad value is a usage error, exit 2). The options are declared once, for both commands."""
    signature = inspect.signature(command)
    # The command's own annotations are strings (postponed evaluation) of its module's names;
    # ``figure``'s may name a type imported only for type checkers, and is not evaluated.
    kept = [p for p in signature.parameters.values() if p.name != "figure"]

    def stub() -> None: ...

    stub.__annotations__ = {p.name: p.annotation for p in kept}
    hints = typing.get_type_hints(stub, globalns=command.__globals__, include_extras=True)
    own = [p.replace(annotation=hints[p.name]) for p in kept]
    added = [inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=default,
                               annotation=annotation)
             for name, annotation, default in FIGURE_OPTIONS]

    @functools.wraps(command)
    def with_options(**given: Any) -> Any:
        from escortctl.reports.figure import options

        chosen = {name: given.pop(name) for name, _, _ in FIGURE_OPTIONS}
        with exit_on(ValueError, 2, usage):
            figure = options(**chosen)
        return command(**given, figure=figure)

    parameters = [*own, *added]
    with_options.__signature__ = signature.replace(parameters=parameters)  # type: ignore[attr-defined]
    with_options.__annotations__ = {p.name: p.annotation for p in parameters}
    return with_options
