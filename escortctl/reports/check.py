"""``escortctl check``: judge runs against their scenario's criteria, from their logs.

A target is a log, or a scenario that is run first (its log kept as
``runs/<name>.check.mcap``, ``runs/<name>-<tag>.check.mcap`` with ``--set`` overrides
(:func:`escortctl.run.default_log_path`): never over a log of ``escortctl run``; with
``--no-log`` none is written and the run is judged from its samples in memory). Every measure
is recomputed from the raw samples of the log (:mod:`escortctl.evaluation`); the criteria come
from the scenario embedded in the log, optionally changed with ``--set criteria.*``. A run that
did not complete (a non-finite state, Ctrl-C) fails the pseudo-criterion ``completed``.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from escortctl import files
from escortctl.evaluation.criteria import CRITERIA
from escortctl.evaluation.judged import Judged, collocated_lines, shown_twists
from escortctl.evaluation.measures import Verdict
from escortctl.log import reader as logreader
from escortctl.reports import Line, quantity
from escortctl.scenario.errors import ScenarioError

if TYPE_CHECKING:
    from escortctl.scenario.loader import Wording

PASS, FAIL, ERROR = "pass", "fail", "error"
#: The warnings a target's text report lists before it counts the rest.
SHOWN_WARNINGS = 3


class UsageError(files.UsageError):
    """A ``--set`` that cannot apply to a log."""


@dataclass
class TargetResult:
    """The outcome of one target."""

    target: str
    outcome: str  # pass | fail | error
    message: str  # one line
    log_path: Path | None = None
    scenario: str = ""
    run_status: str = ""
    after: float = 0.0
    verdicts: list[Verdict] = field(default_factory=list)
    regressions: list[str] = field(default_factory=list)  # against a --baseline
    twists: list[str] = field(default_factory=list)  # twisted cycles at the end
    not_judged: dict[str, str] = field(default_factory=dict)  # criterion -> why it cannot apply
    collocated: list[list[str]] = field(default_factory=list)  # robots a twist put on one point
    #: The run's warning events but the failure the message gives ('t = ... s: message'): a
    #: collision, a disconnected graph, a turn the step cannot resolve.
    warnings: list[str] = field(default_factory=list)
    #: What fails the target beside its verdicts and its run's status, a line each: criteria
    #: that cannot be verified or have nothing left to judge, robots on one point, a motion
    #: the step did not resolve.
    problems: list[str] = field(default_factory=list)

    @property
    def failures(self) -> list[Verdict]:
        return [v for v in self.verdicts if not v.passed]

    @property
    def passed(self) -> bool:
        """Whether the target passed: every criterion met by a run that completed, and no
        :attr:`problems`."""
        return self.outcome == PASS


def expand(targets: Sequence[str]) -> list[str]:
    """The targets with their globs expanded (a glob that matches nothing stays, to be
    reported as missing)."""
    import glob

    expanded: list[str] = []
    for target in targets:
        matches = sorted(glob.glob(target)) if glob.has_magic(target) else [target]
        expanded += matches or [target]
    return expanded


def check_overrides(targets: Sequence[str], overrides: Sequence[str]) -> None:
    """On a log only ``criteria.*`` may be changed; raise :class:`UsageError` otherwise."""
    if not any(t.endswith(".mcap") for t in targets):
        return
    for text in overrides:
        path = text.split("=", 1)[0].strip()
        if not path.startswith("criteria.") or "=" not in text:
            raise UsageError(f"--set {text}: on a log only criteria.* can be changed (e.g. "
                             "--set criteria.radius=0.02); to change anything else, check the "
                             "scenario file")


def refuse_same_files(targets: Sequence[str], overrides: Sequence[str],
                      baseline: Path | None, reports: Sequence[tuple[str, Path | None]],
                      log: bool = True, folder: Path | None = None) -> None:
    """Raise :class:`escortctl.files.SameFileError` when a file ``check`` would write (a
    report, a baseline, the log of a scenario target) is one of its inputs (a target, the
    baseline) or another of its outputs; :class:`UsageError` for a log ``folder`` without a
    ``log``."""
    if not log and folder is not None:
        raise UsageError(f"-o {folder} and --no-log: choose one (--no-log writes no log)")
    inputs = [("the target", Path(t)) for t in targets]
    if baseline is not None:
        inputs.append(("--baseline", baseline))
    scenarios = [t for t in targets if t.endswith((".yaml", ".yml"))]
    logs = [(f"the log of {t}", p) for t, p in log_paths(scenarios, overrides, folder).items()
            ] if log else []
    files.refuse_same_files(inputs, [(w, p) for w, p in reports if p is not None] + logs)


def check_log(path: Path, overrides: Sequence[str] = (), target: str | None = None,
              wording: Wording | None = None) -> TargetResult:
    """Judge the log at ``path``; ``overrides`` are ``criteria.*=value`` settings (an invalid
    one said in ``wording``)."""
    name = target or str(path)
    try:
        log = logreader.read(path)
        judged = log.judged(overrides, wording).judged
    except ScenarioError as exc:  # (the overrides': the log's scenario loads without them)
        return TargetResult(name, ERROR, exc.line(), path)
    except logreader.EmptyLogError as exc:  # a run that failed before its first sample
        was = "was " if exc.status == "interrupted" else ""
        return TargetResult(name, FAIL, f"{name}: the run {was}{exc.status}: {exc.reason}",
                            path, run_status=exc.status)
    except logreader.LogError as exc:
        return TargetResult(name, ERROR, str(exc), path)
    warned = [e.replace(": warning: ", ": ", 1) for e in log.events if ": warning: " in e]
    return judged_result(name, judged, log.status, log.metadata.get("reason", ""), path,
                         warned)


def warning_lines(events: Sequence[Any]) -> list[str]:
    """The warning events of a run (:class:`escortctl.engine.Event`), as a log lists them."""
    return [f"t = {e.t:.3f} s: {e.message}" for e in events if e.level == "warning"]


def judged_result(name: str, judged: Judged, status: str, reason: str, path: Path | None,
                  warnings: Sequence[str] = ()) -> TargetResult:
    """The outcome of a run that ended with ``status`` (and ``reason``), judged, with its
    ``warnings`` (:attr:`TargetResult.warnings`)."""
    after = judged.mission.tolerances.after
    verdicts = judged.verdicts
    result = TargetResult(name, PASS, "", path, judged.mission.name, status, after, verdicts,
                          twists=[str(t) for t in judged.twists],
                          collocated=[list(g) for g in judged.collocated],
                          not_judged=dict(judged.not_judged),
                          warnings=[w for w in warnings if not (reason and reason in w)])
    problems, physical = judged.criterion_problems(), judged.physical_problems()
    result.problems = [*problems, *physical]
    if status != "completed":
        problems.append(f"the run was {status}" if status == "interrupted" else
                        f"the run {status}" + (f" ({reason})" if reason else ""))
    failures = result.failures
    # A pair too close fails both its robots: name it once, where the first of them fails.
    earlier: set[tuple[str, str, str]] = set()
    named = []
    for v in failures:
        if not (v.partner and (v.criterion, v.partner, v.subject) in earlier):
            named.append(v)
        earlier.add((v.criterion, v.subject, v.partner))
    shown = named[:3]
    problems += [v.describe(CRITERIA[v.criterion].unit, after) for v in shown]
    # The lines name pairs, the count is of verdicts: a pair shown stands for two of them.
    doubled = sum(bool(v.partner) and (v.criterion, v.partner, v.subject) in earlier
                  for v in shown)
    if len(named) > 3:
        problems.append(f"and {len(failures) - len(shown) - doubled} more")
    problems += physical  # (said after the failures the count is of)
    if problems:
        result.outcome = FAIL
        both = " (a pair too close fails both its robots)" if doubled else ""
        result.message = (f"{name}: {len(failures)} of {len(verdicts)} criteria failed{both}: "
                          if failures else f"{name}: ") + "; ".join(problems)
    elif not verdicts:
        result.message = f"{name}: no criteria to check (add criteria: to the scenario)"
    else:
        result.message = (f"{name}: the 1 criterion met" if len(verdicts) == 1
                          else f"{name}: all {len(verdicts)} criteria met")
    return result


def run_scenario(path: str, overrides: Sequence[str], log_path: str | None,
                 max_work: float | None = None, engine: str = "auto",
                 allow_assumption_violations: bool = False,
                 on_notice: Callable[[str], None] | None = None,
                 alone: bool = False, background: bool | None = None,
                 wording: Wording | None = None) -> TargetResult:
    """Validate and run a scenario (on ``engine``; Assumption 3's violations as warnings
    with ``allow_assumption_violations``; its errors said in ``wording``, the command line's
    by default), keeping its log at ``log_path`` (None: no log),
    and judge it: from the log when there is one (as a log target is), else from the run's
    samples.

    With ``on_notice`` (a command line that can say so: ``escortctl check``, one job at a
    time), a run that is quicker on numpy than compiling the kernel on a machine without it
    takes numpy while the kernel compiles in the background, as ``escortctl run`` does (the
    README's second command waited 40 s for it), and ``on_notice`` hears, prefixed by the
    path, what :func:`escortctl.run.run` says of the engine. Without it (``ec.check``, the
    workers of ``-j``) the kernel compiles first, as ``ec.simulate`` does. Either way a large
    team whose every-core variant is not built yet takes the one-core variant, the same run
    to the bit, while the other compiles in the background. ``alone``: the process's only
    run, which may take the kernel as plain Python (:mod:`escortctl.engine.plain`).
    ``background=False`` with ``on_notice``: the kernel compiles first, and ``on_notice``
    hears that it does (the workers of ``-j``, which print it themselves).

    A top-level function, so that ``-j N`` can run it in worker processes.
    """
    from escortctl import interrupts

    with interrupts.armed():
        return _run_scenario(path, overrides, log_path, max_work, engine,
                             allow_assumption_violations, on_notice, alone,
                             on_notice is not None if background is None else background,
                             wording)


def _run_scenario(path: str, overrides: Sequence[str], log_path: str | None,
                  max_work: float | None, engine: str, allow: bool,
                  on_notice: Callable[[str], None] | None = None,
                  alone: bool = False, background: bool = False,
                  wording: Wording | None = None) -> TargetResult:
    from escortctl import run
    from escortctl.engine import EngineUnavailableError
    from escortctl.scenario import load
    from escortctl.scenario.loader import CLI_WORDING

    try:
        loaded = load(path, overrides, allow_assumption_violations=allow,
                      wording=wording or CLI_WORDING)
        run.check_work(path, loaded.problem, run.MAX_WORK if max_work is None else max_work)
    except ScenarioError as exc:
        return TargetResult(path, ERROR, exc.line())
    except run.RefusedError as exc:
        return TargetResult(path, ERROR, str(exc))
    destination = None if log_path is None else Path(log_path)
    try:
        if destination is not None:
            run.refuse_special(destination, f"remove it to let check run {path}")
            destination.parent.mkdir(parents=True, exist_ok=True)
        report = run.run(loaded, destination, engine=engine,
                         compile_in_background=background, allow_stand_in=True,
                         allow_plain=alone,
                         on_notice=None if on_notice is None
                         else lambda text: on_notice(f"{path}: {text}"))
    except run.RefusedError as exc:
        return TargetResult(path, ERROR, str(exc))
    except EngineUnavailableError as exc:
        return TargetResult(path, ERROR, f"{path}: --engine {engine}: {exc}")
    except OSError as exc:
        return TargetResult(path, ERROR, f"{destination}: cannot write the log: "
                            f"{exc.strerror or exc}")
    if report.status == "interrupted":
        raise KeyboardInterrupt
    if destination is None:
        return judged_result(path, report.judged, report.status, report.reason, None,
                             warning_lines(report.events))
    return check_log(destination, [o for o in overrides if o.startswith("criteria.")], path)


def log_paths(scenarios: list[str], overrides: Sequence[str] = (), folder: Path | None = None,
              ) -> dict[str, Path]:
    """The log of each scenario target: runs/<name>.check.mcap, or with overrides
    runs/<name>-<tag>.check.mcap (:func:`escortctl.run.default_log_path`; in ``folder``
    instead of runs/ when given), made unique among the targets so that parallel runs never
    share a file."""
    paths: dict[str, Path] = {}
    if not scenarios:  # (a check of logs only imports neither the runner nor yaml)
        return paths
    from escortctl.run import default_log_path
    from escortctl.scenario import yamlio

    taken: set[str] = set()
    for target in scenarios:
        name = Path(target).stem
        try:
            raw = files.read_regular(target, yamlio.MAX_FILE_BYTES)
            if len(raw) <= yamlio.MAX_FILE_BYTES:
                data = yamlio.parse(yamlio.decode(raw, target), target).data
                if isinstance(data.get("name"), str) and data["name"].strip():
                    name = data["name"]
        except (OSError, ScenarioError):
            pass  # the run reports the problem; the file name is good enough here
        unique, k = name, 2
        while unique in taken:
            unique, k = f"{name}-{k}", k + 1
        taken.add(unique)
        path = default_log_path(unique, overrides, "check")
        paths[target] = path if folder is None else folder / path.name
    return paths


def check_targets(targets: list[str], overrides: list[str], jobs: int, *, log: bool = True,
                  max_work: float | None = None, engine: str = "auto",
                  allow_assumption_violations: bool = False, folder: Path | None = None,
                  on_notice: Callable[[str], None] | None = None) -> list[TargetResult]:
    """Run the scenario targets (``jobs`` at a time, in processes; with their logs, in
    ``folder`` if given, unless not ``log``; each refused above ``max_work`` robot-steps; on
    ``engine``) and judge every target; ``on_notice`` hears what a run says of its engine
    (from ``jobs`` workers: that it compiles the kernel first, which a CI job on a fresh
    machine otherwise waits for in silence)."""
    scenarios = [t for t in targets if t.endswith((".yaml", ".yml"))]
    paths = log_paths(scenarios, overrides, folder)
    ran: dict[str, TargetResult] = {}
    if scenarios:
        arguments = [(t, overrides, str(paths[t]) if log else None, max_work, engine,
                      allow_assumption_violations) for t in scenarios]
        if jobs > 1 and len(scenarios) > 1:
            from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

            from escortctl import interrupts

            workers = min(jobs, len(scenarios))
            pool = ProcessPoolExecutor(max_workers=workers, initializer=interrupts.worker_init)
            # A scenario is handed to the pool only when a worker is free: on Ctrl-C (or
            # SIGTERM) the runs under way finish as interrupted and none is left queued (the
            # pool queues more than it runs, and would run them all after the interruption).
            waiting, running = list(enumerate(arguments)), {}
            outputs: list[TargetResult] = [None] * len(arguments)  # type: ignore[list-item]
            try:
                while waiting or running:
                    while waiting and len(running) < workers:
                        k, given = waiting.pop(0)
                        running[pool.submit(run_scenario, *given, on_notice, False, False)] = k
                    done, _ = wait(running, return_when=FIRST_COMPLETED)
                    for future in done:
                        outputs[running.pop(future)] = future.result()
            except BaseException:
                pool.shutdown(wait=True, cancel_futures=True)
                raise
            pool.shutdown()
        else:
            outputs = [run_scenario(*a, on_notice=on_notice, alone=len(arguments) == 1)
                       for a in arguments]
        ran = dict(zip(scenarios, outputs, strict=True))
    results = []
    for target in targets:
        if target in ran:
            results.append(ran[target])
        elif target.endswith(".mcap"):
            results.append(check_log(Path(target), overrides, target))
        else:
            results.append(TargetResult(
                target, ERROR, f"{target}: not a log (.mcap) or a scenario (.yaml)"))
    return results


# ----------------------------------------------------------------------------- reports


def text_lines(result: TargetResult) -> list[Line]:
    """The text report of one target: its criteria table, twisted cycles, regressions and a
    PASS or FAIL line (an unreadable target is one ERROR line, on stderr)."""
    if result.outcome == ERROR:
        return [Line(f"ERROR {result.message}", error=True)]
    log = f"log {result.log_path}" if result.log_path is not None else "no log"
    lines = [f"== {result.target} ({log}, run {result.run_status}"
             + (f", criteria after {result.after:g} s)" if result.verdicts else ")")]
    if result.verdicts:
        lines.append(f"   {'criterion':<17} {'subject':<12} {'worst':>10}  {'settled':>9}  "
                     f"{'tolerance':>9}  result")
    for v in result.verdicts:
        settled = "never" if v.settling_time is None else f"{v.settling_time:.2f} s"
        lines.append(f"   {v.criterion:<17} {v.subject:<12} {v.worst:>10.3g}  {settled:>9}  "
                     f"{v.tolerance:>9g}  {'PASS' if v.passed else 'FAIL'}  "
                     f"({CRITERIA[v.criterion].unit})")
    lines += [f"   NOT JUDGED {name}: {why}" for name, why in result.not_judged.items()]
    lines += [f"   TWISTED {line}" for line in
              shown_twists(result.twists) + collocated_lines(result.collocated)]
    lines += [f"   WARNING {line}" for line in result.warnings[:SHOWN_WARNINGS]]
    if len(result.warnings) > SHOWN_WARNINGS:
        lines.append(f"   WARNING and {len(result.warnings) - SHOWN_WARNINGS} more (--json "
                     "lists them all)")
    lines += [f"   REGRESSION {line}" for line in result.regressions]
    lines.append(f"{'PASS' if result.outcome == PASS else 'FAIL'} {result.message}")
    return [Line(text) for text in lines]


def count_line(results: Sequence[TargetResult]) -> str:
    """The last line of the text report: how many targets passed, failed and were unreadable."""
    counts = {o: sum(r.outcome == o for r in results) for o in (PASS, FAIL, ERROR)}
    return f"{counts[PASS]} passed, {counts[FAIL]} failed, {counts[ERROR]} unreadable"


def exit_code(results: Sequence[TargetResult]) -> int:
    """2 when a target could not be read, else 1 when one failed, else 0."""
    outcomes = {r.outcome for r in results}
    return 2 if ERROR in outcomes else 1 if FAIL in outcomes else 0


def to_json(results: Sequence[TargetResult]) -> dict[str, Any]:
    """The machine-readable report (``--json``)."""
    return {
        "passed": all(r.outcome == PASS for r in results),
        "targets": [{
            "target": r.target, "outcome": r.outcome, "message": r.message,
            "log": str(r.log_path) if r.log_path else None, "scenario": r.scenario,
            "run_status": r.run_status, "after": r.after,
            "criteria": [{"criterion": v.criterion, "subject": v.subject,
                          "worst": _json_number(v.worst), "final": _json_number(v.final),
                          "settling_time": v.settling_time, "tolerance": v.tolerance,
                          "unit": CRITERIA[v.criterion].unit, "passed": v.passed,
                          "bound": "at least" if v.at_least else "at most",
                          "window": "whole run" if v.whole_run else "after",
                          "time": v.time, **({"partner": v.partner} if v.partner else {})}
                         for v in r.verdicts],
            "twists": r.twists,
            "collocated": r.collocated,
            "not_judged": r.not_judged,
            "warnings": r.warnings,
            "problems": r.problems,
        } for r in results],
    }


def _json_number(value: float) -> float | None:
    return value if value == value and abs(value) != float("inf") else None


def junit_xml(results: Sequence[TargetResult]) -> str:
    """JUnit XML: one test suite per target, one test case per criterion and robot or edge."""
    suites = ET.Element("testsuites", name="escortctl check")
    total = failed = errors = 0
    for r in results:
        suite = ET.SubElement(suites, "testsuite", name=r.target)
        cases = 0
        if r.outcome == ERROR:
            case = ET.SubElement(suite, "testcase", name="read", classname=r.target)
            ET.SubElement(case, "error", message=r.message, type="unreadable").text = r.message
            cases, errors = 1, errors + 1
            suite.set("errors", "1")
        else:
            if r.run_status != "completed":
                case = ET.SubElement(suite, "testcase", name="completed", classname=r.target)
                ET.SubElement(case, "failure", type="run", message=(
                    f"the run was {r.run_status}" if r.run_status == "interrupted"
                    else f"the run {r.run_status}"))
                cases += 1
                failed += 1
            for v in r.verdicts:
                case = ET.SubElement(suite, "testcase", name=f"{v.criterion} {v.subject}",
                                     classname=r.scenario or r.target)
                settled = "never" if v.settling_time is None else f"{v.settling_time:.6g} s"
                text = (v.describe(CRITERIA[v.criterion].unit, r.after) if v.at_least else
                        f"worst {v.worst:.6g} {CRITERIA[v.criterion].unit} after {r.after:g} s, "
                        f"tolerance {quantity(v.tolerance, CRITERIA[v.criterion].unit)}, "
                        f"settled {settled}")
                if v.criterion == "spacing" and not v.passed and r.twists:
                    # (each failing edge's case: a few, or a large team's report is gigabytes)
                    text += "; twisted: " + " | ".join(shown_twists(r.twists, 3) + collocated_lines(
                        r.collocated))
                if v.passed:
                    ET.SubElement(case, "system-out").text = text
                else:
                    ET.SubElement(case, "failure", message=text, type="criterion").text = text
                    failed += 1
                cases += 1
            for kind, lines in (("regression", r.regressions), ("target", r.problems)):
                for line in lines:
                    head = line.split(":")[0]
                    case = ET.SubElement(suite, "testcase", classname=r.scenario or r.target,
                                         name=f"baseline {head}" if kind == "regression"
                                         else head)
                    ET.SubElement(case, "failure", message=line, type=kind).text = line
                    cases += 1
                    failed += 1
            suite.set("failures", str(sum(1 for v in r.verdicts if not v.passed)
                                      + (r.run_status != "completed") + len(r.regressions)
                                      + len(r.problems)))
            suite.set("errors", "0")
            if r.warnings:  # (the suite's own output: JUnit viewers show it beside the cases)
                ET.SubElement(suite, "system-err").text = "\n".join(
                    f"WARNING {line}" for line in r.warnings)
        suite.set("tests", str(cases))
        total += cases
    suites.set("tests", str(total))
    suites.set("failures", str(failed))
    suites.set("errors", str(errors))
    ET.indent(suites)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(suites, "unicode") + "\n"


def dump_json(results: Sequence[TargetResult]) -> str:
    return json.dumps(to_json(results), indent=2, allow_nan=False) + "\n"
