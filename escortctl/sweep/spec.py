"""Parameter sweeps and Monte Carlo trials: the sweep file, the trials it draws, and one batch.

A sweep file names a base scenario, a number of trials, a seed and the fields to vary::

    base: ../paper/case-4.yaml
    trials: 1000
    seed: 1
    vary:
      robots: {random_box: [-10, 10, -10, 10]}   # new random initial poses per trial
      control.k1: {uniform: [2, 8]}
      mission.radius: {grid: [2, 3, 4]}

Trial i draws its values from its own generator, ``SeedSequence(seed, spawn_key=(i,))``, in the
file's order, so a trial's values depend on nothing but the sweep file and i: any executor, any
batching and a resumed sweep give the same rows. The grid cells (the product of every ``grid``,
in file order) take the trials in turn: trial i is in cell i mod cells. Every trial also draws
its own ``disturbances.seed`` (unless the file varies it), so noisy scenarios get independent
noise per trial.

Trials whose scenarios differ only in initial poses and seed share one engine call along the
batch axis (:func:`run_batch`); each trial is validated like a scenario (poses are numbers in the
box and cannot make a scenario invalid), and an invalid draw becomes a row with the error.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
from pydantic import Field, ValidationError

from escortctl.evaluation.criteria import CRITERIA
from escortctl.method import unicycle
from escortctl.scenario import yamlio
from escortctl.scenario.errors import Issue, ScenarioError
from escortctl.scenario.model import Model

if TYPE_CHECKING:
    from escortctl.engine import Result
    from escortctl.evaluation.judged import Judged
    from escortctl.problem import Problem

#: The distributions of ``vary`` and how many arguments each takes (None: a list of values).
DISTRIBUTIONS = {"uniform": 2, "log_uniform": 2, "normal": 2, "integer": 2, "choice": None,
                 "grid": None, "random_box": 4}
#: Pose columns in results.csv are written for teams up to this size.
POSE_COLUMNS_UP_TO = 20


class SweepFile(Model):
    """The structure of a sweep file (the distributions are checked by :func:`load`)."""

    base: str = Field(description="the scenario to vary, relative to the sweep file")
    trials: Annotated[int, Field(ge=1, le=10_000_000, strict=True)]
    seed: Annotated[int, Field(ge=0, strict=True)] = 0
    vary: dict[str, dict[str, Any]] = Field(default_factory=dict)


@dataclass(frozen=True)
class Variation:
    """One entry of ``vary``: a dotted path, a distribution and its arguments."""

    path: str
    kind: str
    args: tuple[Any, ...]


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file with its base scenario's bytes."""

    file: str
    source: bytes
    base_file: str
    base_source: bytes
    trials: int
    seed: int
    variations: tuple[Variation, ...]
    robot_ids: tuple[str, ...]
    box_robots: bool  # initial poses are drawn (random_box)
    base: Problem | None = None  # the base scenario, compiled (for the work estimate)
    overrides: tuple[str, ...] = ()  # --set settings applied to the base before every trial's

    @property
    def grid(self) -> list[Variation]:
        return [v for v in self.variations if v.kind == "grid"]

    @property
    def cells(self) -> int:
        return math.prod(len(v.args) for v in self.grid) if self.grid else 1

    @property
    def fingerprint(self) -> str:
        """sha256 of the sweep file, its base and the ``--set`` settings: a resumed sweep must
        match it."""
        from escortctl.run import canonical_settings

        # (the same --set in another order is the same sweep, as it is the same run)
        settings = b"".join(b"\0" + o.encode() for o in canonical_settings(self.overrides))
        return hashlib.sha256(self.source + b"\0" + self.base_source + settings).hexdigest()

    def value_columns(self) -> list[str]:
        columns = [v.path for v in self.variations if v.kind != "random_box"]
        if self.box_robots and len(self.robot_ids) <= POSE_COLUMNS_UP_TO:
            columns += [f"robots.{rid}.{c}" for rid in self.robot_ids for c in ("x", "y", "theta")]
        return columns


@dataclass
class Trial:
    """What trial ``index`` runs: its overrides, drawn poses and seed."""

    index: int
    cell: int
    values: dict[str, Any]  # the drawn scalar values, by path
    overrides: tuple[str, ...]  # --set settings (without the seed and poses)
    seed: int  # its disturbances.seed
    pose: np.ndarray | None = None  # (n, 3) drawn initial poses, or the scenario's
    robot_ids: tuple[str, ...] = ()

    @property
    def group(self) -> tuple[str, ...]:
        """Trials with the same group differ only in poses and seed: one batch."""
        return self.overrides

    def all_overrides(self) -> list[str]:
        """The --set settings that reproduce this trial from the base scenario alone."""
        out = [*self.overrides, f"disturbances.seed={self.seed}"]
        if self.pose is not None:
            out.append("robots=" + json.dumps(
                [{"id": rid, "x": float(x), "y": float(y), "theta": float(th)}
                 for rid, (x, y, th) in zip(self.robot_ids, self.pose.tolist(), strict=True)]))
        return out


def load(path: str | Path, overrides: Sequence[str] = ()) -> Sweep:
    """Read and check a sweep file and its base scenario, with ``overrides`` (``--set``)
    applied to the base before each trial's values; raise :class:`ScenarioError`."""
    from escortctl import files
    from escortctl.scenario import loader

    file = str(path)
    try:
        raw = files.read_regular(path, yamlio.MAX_FILE_BYTES)
    except IsADirectoryError:
        raise ScenarioError([Issue((), "is a directory, not a sweep file", file)]) from None
    except files.NotRegularError as exc:
        raise ScenarioError([Issue((), f"{exc.strerror}; give the path of a sweep file", file)]
                            ) from None
    except OSError as exc:
        raise ScenarioError([Issue((), f"cannot read the file: {exc.strerror or exc}", file)]
                            ) from None
    if len(raw) > yamlio.MAX_FILE_BYTES:
        raise ScenarioError([Issue((), "the file is too large to be a sweep file", file)])
    doc = yamlio.parse(yamlio.decode(raw, file), file)
    if isinstance(doc.data, dict) and "base" not in doc.data and {"robots", "mission"} & set(
            doc.data):
        raise ScenarioError([doc.issue((), "this is a scenario, not a sweep file: a sweep "
                                       "names its scenario (base: FILE), its trials and what "
                                       "they vary (docs/sweeps.md); run a scenario with "
                                       "escortctl run")])
    try:
        spec = SweepFile.model_validate(doc.data)
    except ValidationError as exc:
        raise ScenarioError(loader.model_issues(exc, doc, SweepFile)) from None
    variations, issues = [], []
    for key, entry in spec.vary.items():
        where = ("vary", key)
        kinds = [k for k in entry if k in DISTRIBUTIONS]
        if len(entry) != 1 or len(kinds) != 1:
            issues.append(doc.issue(where, "give exactly one distribution: "
                                    + ", ".join(DISTRIBUTIONS)))
            continue
        kind = kinds[0]
        problem, args = _check_arguments(kind, entry[kind], key)
        if problem:
            issues.append(doc.issue((*where, kind), problem))
        else:
            variations.append(Variation(key, kind, args))
    base_file = os.path.normpath(Path(file).parent / spec.base)
    if issues:
        raise ScenarioError(issues)
    try:
        base = loader.load(base_file, overrides)
    except ScenarioError as exc:
        first = exc.issues[0]
        line, column = doc.locate(("base",))
        raise ScenarioError([Issue(("base",), f"the base scenario {base_file} is invalid: "
                                   f"{first}", file, line, column)]) from None
    return Sweep(file, raw, base_file, base.source, spec.trials, spec.seed, tuple(variations),
                 base.problem.ids, any(v.kind == "random_box" for v in variations),
                 base.problem, tuple(overrides))


def _check_arguments(kind: str, args: Any, path: str) -> tuple[str, tuple[Any, ...]]:
    """('', arguments) or (what is wrong, ())."""
    if kind == "random_box" and path != "robots":
        return "random_box draws initial poses: use it on 'robots' only", ()
    if kind != "random_box" and path == "robots":
        return "robots takes random_box: [xmin, xmax, ymin, ymax]", ()
    count = DISTRIBUTIONS[kind]
    if not isinstance(args, list) or not args:
        shape = "a non-empty list of values" if count is None else f"a list of {count} numbers"
        return f"expected {shape}", ()
    if count is None:
        if not all(isinstance(a, int | float | str | bool) for a in args):
            return "the values must be numbers, strings or booleans", ()
        return "", tuple(args)
    if len(args) != count or not all(isinstance(a, int | float) and not isinstance(a, bool)
                                     and math.isfinite(a) for a in args):
        return f"expected a list of {count} finite numbers", ()
    a, b = args[0], args[1]
    if kind in ("uniform", "log_uniform", "integer", "random_box") and not a < b:
        return f"needs low < high (got [{a}, {b}])", ()
    if kind == "random_box" and not args[2] < args[3]:
        return "the box is [xmin, xmax, ymin, ymax] with xmin < xmax and ymin < ymax", ()
    if kind == "log_uniform" and a <= 0:
        return "log_uniform needs 0 < low < high", ()
    if kind == "normal" and b < 0:
        return "normal is [mean, standard deviation >= 0]", ()
    if kind == "integer" and not all(isinstance(x, int) for x in args):
        return "integer is [low, high] with whole numbers (both included)", ()
    return "", tuple(args)


def draw(sweep: Sweep, index: int) -> Trial:
    """The values of trial ``index`` (see the module docstring)."""
    rng = np.random.default_rng(np.random.SeedSequence(sweep.seed, spawn_key=(index,)))
    cell = index % sweep.cells
    grid_value: dict[str, Any] = {}
    rest = cell
    for v in reversed(sweep.grid):  # mixed radix, last grid fastest
        rest, k = divmod(rest, len(v.args))
        grid_value[v.path] = v.args[k]
    values: dict[str, Any] = {}
    overrides: list[str] = list(sweep.overrides)
    pose = None
    for v in sweep.variations:
        if v.kind == "random_box":
            xmin, xmax, ymin, ymax = v.args
            n = len(sweep.robot_ids)
            pose = np.column_stack([rng.uniform(xmin, xmax, n), rng.uniform(ymin, ymax, n),
                                    rng.uniform(-np.pi, np.pi, n)])
            continue
        if v.kind == "grid":
            value: Any = grid_value[v.path]
        elif v.kind == "uniform":
            value = float(rng.uniform(*v.args))
        elif v.kind == "log_uniform":
            value = float(np.exp(rng.uniform(np.log(v.args[0]), np.log(v.args[1]))))
        elif v.kind == "normal":
            value = float(rng.normal(*v.args))
        elif v.kind == "integer":
            value = int(rng.integers(v.args[0], v.args[1] + 1))
        else:  # choice
            value = v.args[int(rng.integers(len(v.args)))]
        values[v.path] = value
        if v.path != "disturbances.seed":
            overrides.append(f"{v.path}={json.dumps(value)}")
    seed = int(rng.integers(2**31))
    if "disturbances.seed" in values:
        seed = values["disturbances.seed"]
    if pose is not None and len(sweep.robot_ids) <= POSE_COLUMNS_UP_TO:
        for rid, (x, y, th) in zip(sweep.robot_ids, pose.tolist(), strict=True):
            values.update({f"robots.{rid}.x": x, f"robots.{rid}.y": y,
                           f"robots.{rid}.theta": th})
    return Trial(index, cell, values, tuple(overrides), seed, pose, sweep.robot_ids)


# ------------------------------------------------------------------------------- running


@dataclass
class BatchJob:
    """Trials of one group, to run in one engine call (picklable: it crosses processes)."""

    base_file: str
    base_source: bytes
    trials: list[Trial]
    engine: str = "auto"
    allow_assumption_violations: bool = False
    value_columns: list[str] = field(default_factory=list)
    #: --max-work: a trial whose own draw (simulation.dt, simulation.duration, ...) asks for
    #: more is refused as ``run`` refuses it (the sweep's estimate is its base scenario's).
    max_work: float = math.inf


def columns(sweep: Sweep) -> list[str]:
    """The columns of results.csv, in order: three per registered criterion."""
    per_criterion = [f"{c}.{what}" for c in CRITERIA for what in ("passed", "settling_time",
                                                                  "worst")]
    return ["trial", "cell", "status", "passed", *sweep.value_columns(), *per_criterion,
            "twist", "peak_speed", "peak_turn_rate", "min_separation", "contacts", "seed",
            "error", "log"]


def run_batch(job: BatchJob) -> list[dict[str, Any]]:
    """Validate and run the trials of ``job``; one row (a dict of columns) per trial.

    A batch whose run fails (a non-finite state stops the whole batch) is rerun trial by trial,
    so that every trial gets the row it would get alone.
    """
    import escortctl.run
    from escortctl import engine
    from escortctl.evaluation.judged import Mission, judge
    from escortctl.evaluation.samples import Collector, every_step
    from escortctl.scenario import loader

    first = job.trials[0]
    try:
        loaded = loader.load_bytes(
            job.base_source, job.base_file, [*first.overrides, f"disturbances.seed={first.seed}"],
            allow_assumption_violations=job.allow_assumption_violations,
            wording=loader.SWEEP_WORDING)
    except ScenarioError as exc:
        message = exc.line()
        return [_row(job, t, "invalid", error=message) for t in job.trials]
    problem = loaded.problem
    try:
        escortctl.run.check_work(job.base_file, problem, job.max_work)  # each trial's own
    except escortctl.run.RefusedError as exc:
        return [_row(job, t, "invalid", error=str(exc)) for t in job.trials]
    pose = np.stack([problem.initial_pose if t.pose is None else t.pose for t in job.trials])
    collector = Collector(problem.n, problem.edges.count, len(job.trials), problem.body_radius)
    result = engine.simulate(problem, pose, on_frame=collector.add, engine=job.engine,
                             seeds=[t.seed for t in job.trials])
    if result.status == "interrupted":
        raise KeyboardInterrupt
    if result.status == "failed" and len(job.trials) > 1:
        rows = []
        for t in job.trials:
            rows += run_batch(dataclasses.replace(job, trials=[t]))
        return rows
    rows = []
    mission = Mission.of(problem)
    for b, trial in enumerate(job.trials):
        if not collector.frames:
            rows.append(_row(job, trial, result.status, error=result.reason))
            continue
        judged = judge(collector.samples(b, every_step(result, b, problem)), mission)
        rows.append(_row(job, trial, result.status, judged=judged,
                         peak_speed=float(result.peak_speed[b].max()),
                         peak_turn=float(result.peak_turn_rate[b].max()),
                         separation=_separation(result, b), error=result.reason))
    return rows


def _separation(result: Result, b: int) -> tuple[float, int] | None:
    """Member b's smallest gap between two robots over every step (m) and its contacts; None
    for a lone robot."""
    if result.min_gap is None or result.contacts is None or not np.isfinite(result.min_gap[b]):
        return None
    return float(result.min_gap[b]), int(result.contacts[b])


def _twist(windings: np.ndarray) -> int | str:
    """The column ``twist``: the winding number of the most twisted fundamental cycle at the
    end (0: none is twisted; blank when the graph in force is a tree)."""
    return "" if windings.size == 0 else int(windings[np.argmax(np.abs(windings))])


def _row(job: BatchJob, trial: Trial, status: str, *, judged: Judged | None = None,
         peak_speed: float | None = None, peak_turn: float | None = None,
         separation: tuple[float, int] | None = None, error: str = "") -> dict[str, Any]:
    row: dict[str, Any] = {"trial": trial.index, "cell": trial.cell, "status": status,
                           "seed": trial.seed, "error": error, "log": ""}
    for column in job.value_columns:
        row[column] = trial.values.get(column, "")
    by_criterion = judged.by_criterion if judged is not None else {}
    for c in CRITERIA:
        overall = by_criterion.get(c)
        if overall is None:
            row[f"{c}.passed"] = row[f"{c}.settling_time"] = row[f"{c}.worst"] = ""
            continue
        row[f"{c}.passed"] = overall.passed
        row[f"{c}.settling_time"] = ("never" if overall.settling_time is None
                                     else overall.settling_time)
        row[f"{c}.worst"] = overall.worst.worst
    row["passed"] = (status == "completed" and judged is not None and bool(judged.verdicts)
                     and judged.passed)
    row["twist"] = "" if judged is None else _twist(judged.windings)
    row["peak_speed"] = "" if peak_speed is None else peak_speed
    row["peak_turn_rate"] = "" if peak_turn is None else peak_turn
    row["min_separation"], row["contacts"] = ("", "") if separation is None else separation
    return row


def unresolved(sweep: Sweep, rows: Sequence[dict[str, str]]) -> int:
    """The trials whose peak turn a step, as applied (``peak_turn_rate`` clipped to
    ``actuators.w_max``, times ``simulation.dt``: a trial's own when the sweep varies them),
    passed pi, which the fixed step cannot resolve
    (:meth:`escortctl.engine.common.Run.unresolved_turns`)."""
    if sweep.base is None:
        return 0
    dt, w_max = sweep.base.dt, sweep.base.imperfections.w_max
    count = 0
    for r in rows:
        peak = number(r.get("peak_turn_rate", ""))
        if peak is None:
            continue
        step = number(r.get("simulation.dt", "")) or dt
        limit = number(r.get("actuators.w_max", "")) or w_max
        count += bool(unicycle.turn_per_step(peak, limit, step) > unicycle.HALF_TURN)
    return count


def number(text: object) -> float | None:
    """A results.csv cell as a number; None when it is not one (blank, 'never')."""
    try:
        return float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None


def batches(trials: Sequence[Trial], size: int) -> list[list[Trial]]:
    """Trials grouped by what they share, cut into batches of at most ``size``, in order."""
    groups: dict[tuple[str, ...], list[Trial]] = {}
    for t in trials:
        groups.setdefault(t.group, []).append(t)
    out = []
    for members in groups.values():
        out += [members[k:k + size] for k in range(0, len(members), size)]
    return sorted(out, key=lambda b: b[0].index)
