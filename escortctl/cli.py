"""The ``escortctl`` command line: parses arguments and calls the library.

Heavy modules (scipy, sympy, matplotlib, the engine) are imported inside the commands that use
them, so that ``escortctl --help`` stays fast.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from escortctl import __version__

app = typer.Typer(
    name="escortctl",
    help="Simulate teams of unicycle robots escorting and patrolling a moving target, "
    "and check that they did it.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", metavar="PATH=VALUE",
                 help="Override a scenario field, e.g. --set control.k1=4 (repeatable)."),
]
AllowOption = Annotated[
    bool,
    typer.Option("--allow-assumption-violations",
                 help="Report violations of Assumption 3 as warnings instead of errors."),
]


def _version(value: bool) -> None:
    if value:
        typer.echo(f"escortctl {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """Simulate teams of unicycle robots escorting and patrolling a moving target."""


def _err(line: str) -> None:
    typer.echo(line, err=True)


@app.command()
def validate(
    files: Annotated[list[Path], typer.Argument(help="Scenario files (.yaml).",
                                                show_default=False)],
    set_: SetOption = None,
    allow_assumption_violations: AllowOption = False,
) -> None:
    """Check scenario files; print every problem as FILE:LINE:COL: field: message.

    Exit 0 when every file is valid, 1 when any is not, 2 on usage errors.
    """
    from escortctl.errors import ScenarioError
    from escortctl.validation import load

    failed = 0
    for file in files:
        try:
            loaded = load(file, set_ or (),
                          allow_assumption_violations=allow_assumption_violations)
        except ScenarioError as exc:
            failed += 1
            for issue in exc.issues:
                _err(str(issue))
            continue
        for warning in loaded.warnings:
            _err(str(warning))
        p = loaded.problem
        typer.echo(f"{file}: valid ({p.n} robots, {p.edges.count} edges, smallest eigenvalue "
                   f"of H = {loaded.facts.smallest_eigenvalue:.4g}, peak target speed "
                   f"{loaded.facts.peak_target_speed:.4g} m/s)")
    if failed:
        if len(files) > 1:
            _err(f"{failed} of {len(files)} files are invalid")
        raise typer.Exit(1)


@app.command()
def schema(
    output: Annotated[Path | None, typer.Option("-o", "--output",
                                                help="Write to this file instead of stdout.")
                      ] = None,
) -> None:
    """Print the JSON Schema of scenario files (for editors and other tools)."""
    from escortctl.scenario import json_schema

    text = json.dumps(json_schema(), indent=2) + "\n"
    if output is None:
        sys.stdout.write(text)
    else:
        output.write_text(text)
