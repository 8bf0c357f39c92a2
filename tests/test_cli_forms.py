"""Every ``escortctl ...`` form the README and docs/ show parses with the app: the docs cannot
promise a form the command line refuses (issue 15: ``--panels P ...`` was refused), and the
options that mean the same are accepted by every command that should take them."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
import typer

from .commandline import cli
from .conftest import ROOT

try:  # typer >= 0.20 carries its own copy of click
    from typer._click import exceptions as click_errors
except ImportError:  # pragma: no cover - older typer on click
    from click import exceptions as click_errors  # type: ignore[no-redef]

PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.S | re.M)
SPAN = re.compile(r"`(escortctl [^`]+)`")
#: Placeholders of numbers in synopses.
NUMBERS = {"INTEGER", "NUMBER", "N"}


def forms(page: Path) -> list[tuple[int, str]]:
    """(line, form) of every command in ``page``: lines of code blocks that start with
    ``escortctl`` (or ``$ escortctl``), and code spans in the prose."""
    text = page.read_text()
    found = []
    for block in FENCE.finditer(text):
        start = text.count("\n", 0, block.start()) + 2
        lines, k = block.group(1).splitlines(), 0
        while k < len(lines):
            line, first = lines[k], k
            while line.endswith("\\") and k + 1 < len(lines):  # a command that goes on
                k += 1
                line = line[:-1] + " " + lines[k].strip()
            match = re.match(r"^\s*(?:\$ )?(?:[A-Z_]+=\S+ )*(escortctl(?: .*)?)$", line)
            if match:
                found.append((start + first, match.group(1)))
            k += 1
    prose = FENCE.sub(lambda m: "\n" * m.group(0).count("\n"), text)
    found += [(prose.count("\n", 0, m.start()) + 1, " ".join(m.group(1).split()))
              for m in SPAN.finditer(prose)]
    return found


def words(form: str) -> list[str]:
    """The arguments a synopsis or an example stands for: comments and redirections dropped,
    ``[X]...`` as X twice, ``[X]`` as X, ``A...`` as A twice (``T,T,...`` is one value),
    ``a|b`` as a, numbers for number placeholders."""
    form = re.split(r"\s+#|\s+>|\s+\|\s+|\s+&&", form)[0]
    while re.search(r"\[[^\[\]]*\]", form):
        form = re.sub(r"\[([^\[\]]*)\]\.\.\.", r"\1 \1", form)
        form = re.sub(r"\[([^\[\]]*)\]", r"\1", form)
    out = []
    for word in shlex.split(form)[1:]:
        # FILES... is one or more; T,T,... is one value, a list.
        repeat = 2 if word.endswith("...") and not word.endswith(",...") and word != "..." else 1
        word = word.removesuffix("...") if repeat == 2 else word
        if "|" in word and not word.startswith("-"):
            word = word.split("|")[0]
        out += ["1" if word in NUMBERS else word] * repeat
    return out


def documented() -> list[tuple[str, list[str]]]:
    cases = []
    for page in PAGES:
        for line, form in forms(page):
            args = words(form)
            if (len(args) < 2 and args[:1] != ["--help"]) or args[0].endswith(":") or \
                    args[0] in ("...", "COMMAND"):
                continue  # a command named in prose, an error message, an elision
            if len(args) > 1 and args[1] == "...":
                continue  # `escortctl sweep ... -j 2`: arguments left out
            cases.append((f"{page.relative_to(ROOT)}:{line}", args))
    return cases


CASES = documented()


def _group():
    from escortctl.cli import app

    return typer.main.get_command(app)


def _a_value(command, args: list[str], k: int) -> bool:
    """Whether ``args[k]`` is the value of the option before it."""
    before = args[k - 1]
    return any(before in p.opts and not getattr(p, "is_flag", False)
               for p in command.params if p.param_type_name == "option")


def parse(args: list[str]) -> None:
    """Parse ``args`` as the app would, without running the command."""
    group = _group()
    command = None
    try:
        if args[0].startswith("-"):
            group.make_context("escortctl", list(args))
            return
        command = group.get_command(group.make_context("escortctl", [args[0]]), args[0])
        assert command is not None, f"no command {args[0]}"
        if len(args) == 2 and args[1].startswith("-"):
            # `escortctl sweep --scheduler` in prose: the option must be the command's.
            assert args[1] in {o for p in command.params for o in p.opts}, args
            return
        command.make_context(f"escortctl {args[0]}", list(args[1:]))
    except typer.Exit:
        return  # --help, --version
    except click_errors.MissingParameter as exc:
        # `escortctl check -j 2` in prose names an option (and its value), not a whole
        # command line: no argument is given, and only the argument is missing.
        if exc.param is None or exc.param.param_type_name != "argument" or any(
                not a.startswith("-") and not _a_value(command, args, k)
                for k, a in enumerate(args[1:], 1)):
            raise


def test_the_docs_show_forms() -> None:
    assert len(CASES) > 40
    shown = {args[0] for _, args in CASES}
    assert {"run", "check", "sweep", "plot", "compare", "export", "show"} <= shown


@pytest.mark.parametrize(("where", "args"), CASES, ids=[c[0] for c in CASES])
def test_a_documented_form_parses(where: str, args: list[str]) -> None:
    try:
        parse(args)
    except click_errors.UsageError as exc:
        pytest.fail(f"{where}: escortctl {' '.join(args)}: {exc.format_message()}")


def test_the_old_panels_form_is_refused_and_the_documented_one_parses() -> None:
    with pytest.raises(click_errors.UsageError):
        parse(["plot", "LOG", "--panels", "radius", "spacing"])
    parse(["plot", "LOG", "--panels", "radius", "--panels", "spacing"])
    assert "--panels P ..." not in "".join(p.read_text() for p in PAGES)


@pytest.mark.parametrize("command", ["run", "check", "sweep"])
def test_every_command_that_runs_a_scenario_takes_the_same_options(command: str) -> None:
    group = _group()
    params = group.get_command(group.make_context("escortctl", [command]), command).params
    opts = {o for p in params for o in p.opts}
    assert {"--set", "--engine", "--allow-assumption-violations", "-q", "--quiet", "-o",
            "--max-work"} <= opts


def test_commands_that_draw_take_the_same_figure_options() -> None:
    group = _group()
    for command in ("plot", "compare"):
        params = group.get_command(group.make_context("escortctl", [command]), command).params
        assert {"--format", "--panels", "-o"} <= {o for p in params for o in p.opts}


def test_help_text_is_not_rich_markup() -> None:
    done = cli("sweep", "--help")
    assert done.returncode == 0
    assert "escortctl[dask]" in " ".join(done.stdout.split())
    assert "[-<hash of --set>]" in " ".join(cli("check", "-h").stdout.split())
