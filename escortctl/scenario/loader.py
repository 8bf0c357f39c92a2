"""Load a scenario file and validate it completely, reporting every problem with its line.

The stages, each reporting ``FILE:LINE:COL: field.path: message`` issues:

1. bytes -> UTF-8 text -> YAML with positions (:mod:`escortctl.scenario.yamlio`);
2. ``--set path=value`` overrides applied to the data;
3. ``params`` evaluated in order (each may use the ones before it);
4. the pydantic model (:mod:`escortctl.scenario.model`): structure, types, ranges, unknown keys
   with "did you mean" suggestions;
5. compilation (:mod:`escortctl.problem`): cross-field rules, graph, spacing, trajectory;
6. Assumption 3, as errors or, with ``allow_assumption_violations``, as warnings.
"""

from __future__ import annotations

import difflib
import math
import re
import types
import typing
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from pydantic import BaseModel, ValidationError

from escortctl.problem import Facts, Problem
from escortctl.scenario import expressions, fields, yamlio
from escortctl.scenario.compile import assumption_issues, compile_scenario
from escortctl.scenario.errors import ExpressionError, FieldPath, Issue, ScenarioError
from escortctl.scenario.model import UNION_TAGS, Scenario

_RESERVED = {"t", *expressions.CONSTANTS, *expressions.FUNCTIONS}
#: Error types raised by escortctl's own validators; their messages are shown as they are.
_OWN_ERRORS = {"expression", "number", "edge", "spacing", "graph", "target", "mission", "box",
               "robots"}
_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass
class LoadedScenario:
    """A scenario that passed validation, compiled, with what validation found out."""

    file: str
    source: bytes
    scenario: Scenario
    problem: Problem
    facts: Facts
    warnings: list[Issue] = field(default_factory=list)
    overrides: tuple[str, ...] = ()  # the --set settings applied on top of the file


class Wording(NamedTuple):
    """How messages name what the caller set: the command line's options, or Python's."""

    overridden: str = "set with --set"  # said of an issue in a field an override set
    setting: str = "--set {}"  # an override named in its own error (one that is no path=value)
    allow: str = "--allow-assumption-violations to run anyway"  # said of Assumption 3's


#: The command line's words, and the Python API's (escortctl.api.scenarios).
CLI_WORDING = Wording()
#: A sweep's trials: their settings are its draws and its --set.
SWEEP_WORDING = Wording(overridden="as the sweep set it: a draw or --set")
PYTHON_WORDING = Wording(overridden="set by the overrides", setting="overrides {!r}",
                        allow="allow_assumption_violations=True to run anyway")


def load(path: str | Path, overrides: Sequence[str] = (), *,
         allow_assumption_violations: bool = False, wording: Wording = CLI_WORDING,
         ) -> LoadedScenario:
    """Read, validate and compile the scenario at ``path``; raise :class:`ScenarioError`."""
    from escortctl import files

    file = str(path)
    try:
        # A FIFO, a device or a socket is refused before it is read (a FIFO with no writer
        # would block for ever, /dev/zero never ends); at most one byte past the limit is read.
        raw = files.read_regular(path, yamlio.MAX_FILE_BYTES)
    except IsADirectoryError:
        raise ScenarioError([Issue((), "is a directory, not a scenario file", file)]) from None
    except files.NotRegularError as exc:
        raise ScenarioError([Issue((), f"{exc.strerror}; give the path of a scenario file",
                                   file)]) from None
    except OSError as exc:
        raise ScenarioError([Issue((), f"cannot read the file: {exc.strerror or exc}", file)]
                            ) from None
    return load_bytes(raw, file, overrides, allow_assumption_violations=allow_assumption_violations,
                      wording=wording)


def load_bytes(raw: bytes, file: str = "<scenario>", overrides: Sequence[str] = (), *,
               allow_assumption_violations: bool = False, wording: Wording = CLI_WORDING,
               ) -> LoadedScenario:
    """Validate and compile scenario bytes; ``file`` names them in messages, ``wording`` what
    the caller set."""
    if len(raw) > yamlio.MAX_FILE_BYTES:
        raise ScenarioError([Issue((), f"the file is larger than {yamlio.MAX_FILE_BYTES} bytes; "
                                   "this is not a scenario", file)])
    doc = yamlio.parse(yamlio.decode(raw, file), file)
    overridden = _apply_overrides(doc, overrides, wording)

    def issue(path: FieldPath, message: str, warning: bool = False,
              column_offset: int = 0) -> Issue:
        shown = tuple(p for p in path if p != "<key>")
        if any(shown[: len(o)] == o for o in overridden) or _made_by(shown, overridden, doc):
            return Issue(shown, f"{message} ({wording.overridden})", file, None, None, warning)
        line, column = doc.locate(path)
        if column is not None and column_offset:
            column += column_offset
        # A check across fields (duration and dt) reported at a line the override left as it
        # was: the line is fine, the value set beside it is what collides.
        beside = [o for o in overridden if len(o) == len(shown) >= 2 and o[:-1] == shown[:-1]
                  and re.search(rf"\b{re.escape(str(o[-1]))}\b", message)]  # (one it names)
        if beside:
            named = ", ".join(".".join(map(str, o)) for o in dict.fromkeys(beside))
            message = f"{message} (with {named} {wording.overridden})"
        return Issue(shown, message, file, line, column, warning)

    params, issues = _evaluate_params(doc.data.get("params"), issue)
    data = dict(doc.data)
    if "params" in data and isinstance(data["params"], dict):
        data["params"] = params
    try:
        scenario = Scenario.model_validate(data, context={"params": params})
    except ValidationError as exc:
        issues += [issue(loc, message, column_offset=offset)
                   for loc, message, offset in _pydantic_issues(exc, doc)]
    if issues:
        raise ScenarioError(_sorted(issues))
    # Said with any error below too: degrees typed as rad cause errors (a log rate too slow
    # for w_d = 90 rad/s) whose real fix is the unit.
    degrees = [issue(path, message, warning=True) for path, message in
               _degree_warnings(doc.data, scenario)]
    try:
        # Extreme numbers (weights of 1e308) overflow inside scipy; the checks below report
        # them, so the warnings would only add unformatted lines.
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            problem, facts = compile_scenario(scenario)
    except ScenarioError as exc:
        raise ScenarioError(_sorted([issue(i.path, i.message) for i in exc.issues] + degrees)
                            ) from None
    except ExpressionError as exc:  # a derivative that cannot be evaluated
        raise ScenarioError([issue(("target",), str(exc))]) from None
    found = [issue(i.path, i.message, warning=allow_assumption_violations)
             for i in assumption_issues(problem, facts)]
    degrees += [issue(path, message, warning=True) for path, message in _overlaps(problem)]
    if found and not allow_assumption_violations:
        raise ScenarioError(_sorted(
            [Issue(i.path, f"{i.message} ({wording.allow})", i.file, i.line, i.column)
             for i in found] + degrees))
    return LoadedScenario(file, raw, scenario, problem, facts, _sorted(degrees + found),
                          tuple(overrides))


#: Overlapping start bodies are named one by one up to this many pairs.
OVERLAPS_LISTED = 3


def _overlaps(problem: Problem) -> list[tuple[FieldPath, str]]:
    """Robots whose bodies overlap at t = 0: a collision before the first step."""
    radius = problem.body_radius
    if problem.n < 2 or not radius.max() > 0:
        return []
    from escortctl.method import separation

    points = problem.initial_pose[None, :, :2]
    pairs = separation.contacts(points, radius)
    out: list[tuple[FieldPath, str]] = []
    for _, i, j in pairs[:OVERLAPS_LISTED].tolist():
        apart = float(np.hypot(*(points[0, j] - points[0, i])))
        out.append((("robots", j), f"robots {problem.ids[i]} and {problem.ids[j]} start "
                    f"overlapping: centres {apart:.3g} m apart, radii {radius[i]:g} + "
                    f"{radius[j]:g} (a collision at t = 0)"))
    if len(pairs) > OVERLAPS_LISTED:
        more = len(pairs) - OVERLAPS_LISTED
        # (at the last named pair's robot, so that it is said after the pairs it follows)
        out.append((out[-1][0], "1 more pair of robots starts overlapping" if more == 1
                    else f"{more} more pairs of robots start overlapping"))
    return out


#: A bare angle beyond a full turn is almost surely degrees typed by habit (90, 72, 120).
FULL_TURN = 2.0 * math.pi
#: A bare |w_d| above one turn per second (2 pi rad/s) is almost surely deg/s: at a radius of
#: 1 m it already asks 6.3 m/s of a ground robot, and the degree values people type (30, 45,
#: 60, 90 deg/s) are all above it, while the paper's rates (0.5-2.5 rad/s) are far below.
FAST_TURN = 2.0 * math.pi


def _degree_warnings(data: dict[str, Any], scenario: Scenario) -> list[tuple[FieldPath, str]]:
    """Bare angles and angular velocities that look like degrees, with the fix."""

    def bare(raw: Any) -> bool:
        """Written without degrees, and not plainly in radians (an expression with pi)."""
        return not (isinstance(raw, str) and ("deg" in raw or fields.in_radians(raw)))

    def shown(raw: Any) -> str:
        """``raw`` as it takes a unit suffix: a sum in parentheses (``(1 + 1)``)."""
        return fields.suffixable(str(raw).strip())

    out: list[tuple[FieldPath, str]] = []
    robots, mission = data.get("robots"), data.get("mission")
    if isinstance(robots, list):
        for k, (entry, robot) in enumerate(zip(robots, scenario.robots, strict=False)):
            raw = entry.get("theta") if isinstance(entry, dict) else None
            if raw is not None and bare(raw) and abs(robot.theta) > FULL_TURN:
                out.append((("robots", k, "theta"), f"{robot.theta:g} rad is more than a full "
                            f"turn; if you meant degrees, write {shown(raw)}deg"))
    if isinstance(mission, dict):
        raw_rate = mission.get("angular_velocity")
        w_d = scenario.mission.angular_velocity
        if raw_rate is not None and bare(raw_rate) and abs(w_d) > FAST_TURN:
            out.append((("mission", "angular_velocity"), f"{w_d:g} rad/s is more than a turn "
                        f"per second around the target; if you meant degrees per second, "
                        f"write {shown(raw_rate)}deg/s"))
        spacing = mission.get("spacing")
        if isinstance(spacing, list) and isinstance(scenario.mission.spacing, list):
            for k, (entry, (_, _, delta)) in enumerate(
                    zip(spacing, scenario.mission.spacing, strict=False)):
                raw = entry[2] if isinstance(entry, list) and len(entry) == 3 else None
                if raw is not None and bare(raw) and abs(delta) > FULL_TURN:
                    out.append((("mission", "spacing", k, 2), f"delta = {delta:g} rad is more "
                                f"than a full turn; if you meant degrees, write "
                                f"{shown(raw)}deg"))
    criteria = data.get("criteria")
    if isinstance(criteria, dict):
        # Tolerances so loose that they cannot fail a real formation: degrees typed bare.
        spacing_tol = getattr(scenario.criteria, "spacing", None)
        raw = criteria.get("spacing")
        if raw is not None and bare(raw) and spacing_tol is not None and spacing_tol > 1.0:
            out.append((("criteria", "spacing"), f"{spacing_tol:g} rad "
                        f"({math.degrees(spacing_tol):.0f} deg) passes edges that far off "
                        f"their spacing; if you meant degrees, write {shown(raw)}deg"))
        rate_tol = getattr(scenario.criteria, "angular_velocity", None)
        raw = criteria.get("angular_velocity")
        w_d = abs(scenario.mission.angular_velocity)
        if raw is not None and bare(raw) and rate_tol is not None and rate_tol >= w_d:
            out.append((("criteria", "angular_velocity"), f"{rate_tol:g} rad/s is at least "
                        f"|w_d| = {w_d:g} rad/s: a robot that does not go round passes; if "
                        f"you meant degrees per second, write {shown(raw)}deg/s"))
    return out


def model_issues(exc: ValidationError, doc: yamlio.Document,
                 root: type[BaseModel]) -> list[Issue]:
    """One-line issues, with positions, for a pydantic error of another file format."""
    return [Issue(tuple(p for p in loc if p != "<key>"), message, doc.file, *doc.locate(loc))
            for loc, message, _ in _pydantic_issues(exc, doc, root)]


def _sorted(issues: list[Issue]) -> list[Issue]:
    return sorted(issues, key=lambda i: (i.line or 0, i.column or 0))


# ----------------------------------------------------------------------------- overrides


def _apply_overrides(doc: yamlio.Document, overrides: Sequence[str],
                     wording: Wording = CLI_WORDING) -> list[FieldPath]:
    """Apply ``path=value`` overrides to ``doc.data`` in place; return the paths set.

    ``path`` is dotted (``control.k1``, ``robots.0.x``); ``value`` is read as YAML, so numbers,
    lists and strings work as in the file.
    """
    done: list[FieldPath] = []
    for text in overrides:
        where = wording.setting.format(text if len(text) <= 60 else text[:57] + "...")
        if "=" not in text:
            raise ScenarioError([Issue((), f"{where}: expected path=value, e.g. control.k1=4",
                                       doc.file)])
        dotted, value_text = text.split("=", 1)
        parts: list[str | int] = [int(p) if p.isdigit() else p for p in dotted.strip().split(".")]
        if not dotted.strip() or any(p == "" for p in parts):
            raise ScenarioError([Issue((), f"{where}: empty path", doc.file)])
        value = yamlio.parse_value(value_text, doc.file, where) if value_text.strip() else ""
        node: Any = doc.data
        for k, part in enumerate(parts[:-1]):
            child = node[part] if _has(node, part) else None
            if child is None:
                if not isinstance(node, dict) or isinstance(part, int):
                    raise ScenarioError([Issue(tuple(parts[: k + 1]), f"{where}: there is no "
                                               "such element to set", doc.file)])
                child = node[part] = {}
            if not isinstance(child, dict | list):
                raise ScenarioError([Issue(tuple(parts[: k + 1]), f"{where}: is a value, not "
                                           "a section", doc.file)])
            node = child
        last = parts[-1]
        if isinstance(node, list) and not isinstance(last, int):
            raise ScenarioError([Issue(tuple(parts), f"{where}: {last!r} is not an index of a "
                                       f"list; give a number (e.g. robots.0.x)", doc.file)])
        if isinstance(node, list) and not last < len(node):
            raise ScenarioError([Issue(tuple(parts), f"{where}: index out of range", doc.file)])
        node[last] = value
        done.append(tuple(str(p) if isinstance(p, str) else p for p in parts))
    return done


def _made_by(shown: FieldPath, overridden: Sequence[FieldPath], doc: yamlio.Document) -> bool:
    """Whether ``shown`` is a section the file does not have, made by an override (a typo in
    its first part, ``contrl.k1``): the issue is the override's, not the file's nearest line."""
    return bool(shown) and shown not in doc.positions and (*shown, "<key>") not in doc.positions \
        and any(o[: len(shown)] == shown for o in overridden)


def _has(node: Any, part: str | int) -> bool:
    if isinstance(node, dict):
        return part in node
    return isinstance(node, list) and isinstance(part, int) and part < len(node)


# ----------------------------------------------------------------------------- params


def _evaluate_params(raw: Any, issue: Any) -> tuple[dict[str, float], list[Issue]]:
    params: dict[str, float] = {}
    issues: list[Issue] = []
    if raw is None:
        return params, issues
    if not isinstance(raw, dict):
        return params, [issue(("params",), "params must be a mapping of name: value")]
    for name, value in raw.items():
        path = ("params", str(name))
        if not isinstance(name, str) or not _IDENTIFIER.match(name):
            issues.append(issue(path, "a param name must be an identifier (letters, digits, _)"))
        elif name in _RESERVED:
            issues.append(issue(path, f"{name!r} is reserved (t, pi, e, deg and function names); "
                                "choose another name"))
        else:
            early = _not_yet_defined(name, raw, params, issue)
            if early is not None:
                issues.append(early)
                params[name] = 1.0
                continue
            try:
                params[name] = expressions.constant(value, params)
            except ExpressionError as exc:
                issues.append(issue(path, str(exc)))
                params[name] = 1.0  # a stand-in, so uses of it are not reported as unknown
    return params, issues


def _not_yet_defined(name: str, raw: dict[Any, Any], params: dict[str, float], issue: Any,
                     ) -> Issue | None:
    """The issue of a param that uses a param defined after it (or itself): params are
    evaluated in order, each from the ones before it. A cycle is named as one."""

    def pending(x: str) -> list[str]:
        return [u for u in expressions.names_in(raw[x]) if u in raw and u not in params]

    later = pending(name)
    if not later:
        return None
    stack, seen = [(name, [name])], {name}
    while stack:  # a path of pending names back to ``name`` is a cycle
        node, trail = stack.pop()
        for used in pending(node):
            if used == name and trail == [name]:
                return issue(("params", name), f"`{name}` refers to itself; give it a number")
            if used == name:
                return issue(("params", name), "params refer to each other: "
                             f"{' -> '.join([*trail, name])}; give one of them a number")
            if used not in seen:
                seen.add(used)
                stack.append((used, [*trail, used]))
    line, _ = _param_line(issue, later[0])
    where = f" (line {line})" if line else ""
    return issue(("params", name), f"`{later[0]}` is defined later in params{where}; params "
                 f"are read in order, so move {later[0]} above {name}")


def _param_line(issue: Any, name: str) -> tuple[int | None, int | None]:
    found = issue(("params", name), "")
    return found.line, found.column


# ----------------------------------------------------------------------------- pydantic errors


def _pydantic_issues(exc: ValidationError, doc: yamlio.Document,
                     root: type[BaseModel] = Scenario) -> list[tuple[FieldPath, str, int]]:
    """(path, message, column offset inside the value) of every pydantic error of a ``root``
    model (the scenario, or another file format such as a sweep's)."""
    out: list[tuple[FieldPath, str]] = []
    offsets: dict[int, int] = {}
    for err in exc.errors(include_url=False):
        loc = tuple(p for p in err["loc"] if p not in UNION_TAGS)
        kind = err["type"]
        got = err.get("input")
        column = (err.get("ctx") or {}).get("column")
        if kind == "expression" and column and doc.positions.get(loc) is not None:
            offsets[len(out)] = int(column) - 1
        if kind == "extra_forbidden":
            key = str(loc[-1])
            allowed = sorted(_allowed_keys(loc[:-1], root))
            close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
            hint = (f"did you mean {close[0]!r}?" if close
                    else f"allowed keys here: {', '.join(allowed)}")
            out.append(((*loc, "<key>"), f"unknown key {key!r}; {hint}"))
        elif kind == "missing":
            out.append((loc, "is required but missing"))
        elif kind in ("model_type", "model_attributes_type", "dict_type"):
            out.append((loc, f"expected a mapping of key: value, got {_kind(got)}"))
        elif kind in ("list_type", "tuple_type"):
            out.append((loc, f"expected a list, got {_kind(got)}"))
        elif kind == "literal_error":
            options = re.findall(r"'([^']*)'", err.get("ctx", {}).get("expected", ""))
            close = difflib.get_close_matches(str(got), options, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            also = " or a list of [i, j, delta_ij]" if loc[-1:] == ("spacing",) else ""
            out.append((loc, f"must be one of {', '.join(options)}{also} (got {_show(got)})"
                        f"{hint}"))
        elif kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
            ctx = err.get("ctx", {})
            bound = next(iter(ctx.values())) if ctx else "?"
            sign = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<",
                    "less_than_equal": "<="}[kind]
            out.append((loc, f"must be {sign} {bound} (got {_show(got)})"))
        elif kind in ("float_type", "float_parsing", "finite_number"):
            out.append((loc, f"expected a number or a constant expression, got {_show(got)}"))
        elif kind in ("too_short", "too_long"):
            ctx = err.get("ctx", {})
            bound = ctx.get("min_length") if kind == "too_short" else ctx.get("max_length")
            if kind == "too_short" and bound == 1:
                out.append((loc, "must not be empty"))
            else:
                word = "at least" if kind == "too_short" else "at most"
                out.append((loc, f"needs {word} {bound} items (got {ctx.get('actual_length')})"))
        elif kind == "string_pattern_mismatch":
            out.append((loc, f"{_show(got)} may only contain ASCII letters and digits, '_', '.' "
                        "and '-'"))
        elif kind == "value_error" or kind in _OWN_ERRORS:
            out.append((loc, err["msg"].removeprefix("Value error, ")))
        else:
            out.append((loc, f"{err['msg'][0].lower()}{err['msg'][1:]} (got {_show(got)})"))
    # A typo of a required key gives "unknown key 'raduis'; did you mean 'radius'?" and
    # "radius is missing": one problem, so keep the first line only.
    suggested = {(*loc[:-2], m.group(1)) for loc, message in out
                 if loc[-1:] == ("<key>",) and (m := re.search(r"did you mean '([^']+)'", message))}
    return [(loc, message, offsets.get(k, 0)) for k, (loc, message) in enumerate(out)
            if not (message == "is required but missing" and loc in suggested)]


def _kind(value: Any) -> str:
    names = {list: "a list", dict: "a mapping", str: "a string", bool: "a boolean",
             int: "a number", float: "a number", type(None): "nothing"}
    return names.get(type(value), type(value).__name__)


def _show(value: Any) -> str:
    text = repr(value) if not isinstance(value, dict | list) else type(value).__name__
    return text if len(text) <= 40 else text[:37] + "..."


def _allowed_keys(path: FieldPath, root: type[BaseModel] = Scenario) -> set[str]:
    """The keys the model accepts at ``path`` (for "did you mean" suggestions)."""
    current: list[Any] = [root]
    for part in path:
        current = [nxt for tp in current for nxt in _step(tp, part)]
    keys: set[str] = set()
    for tp in current:
        for base in _unwrap(tp):
            if isinstance(base, type) and issubclass(base, BaseModel):
                keys |= set(base.model_fields)
    return keys


def _unwrap(tp: Any) -> list[Any]:
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return _unwrap(typing.get_args(tp)[0])
    if origin is typing.Union or origin is types.UnionType:
        return [b for arg in typing.get_args(tp) for b in _unwrap(arg)]
    return [tp]


def _step(tp: Any, part: str | int) -> list[Any]:
    out = []
    for base in _unwrap(tp):
        origin = typing.get_origin(base)
        if isinstance(base, type) and issubclass(base, BaseModel) and isinstance(part, str):
            if part in base.model_fields:
                out.append(base.model_fields[part].annotation)
        elif origin in (list, tuple) and isinstance(part, int):
            out.extend(typing.get_args(base)[:1])
        elif origin is dict and isinstance(part, str):
            out.append(typing.get_args(base)[1])
    return out
