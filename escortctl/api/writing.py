"""A run's tables as files (``escortctl export``): CSV, Parquet, npz or JSON.

Every format holds the columns of :func:`escortctl.api.tables.table` with units in their
names (``t_s``, ``x_m``, ``v_m_per_s``):

- ``csv``: a header row, then one row per table row; floats as their shortest round-trip text
  (read back, they are the same float64), ``nan``/``inf`` as such, booleans ``true``/``false``.
  Nothing beyond the core install;
- ``parquet``: one column each, typed (needs pyarrow: ``pip install 'escortctl[data]'``); the
  units are also in the file's metadata (``escortctl.units``);
- ``npz``: one array per column (``numpy.load``; strings as unicode arrays, no pickles);
- ``json``: an object of columns, ``{"t_s": [...], "x_m": [...], ...}``, nan and inf as null
  (``pandas.read_json``, R's ``jsonlite::fromJSON``).

Files are written whole or not at all (:func:`escortctl.files.write_atomic`), never over the
log they come from.
"""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from escortctl.api.tables import MissingExtraError, Table

if TYPE_CHECKING:
    from escortctl.api.runs import Run

__all__ = ["FORMATS", "STDOUT", "choose", "default_output", "encode", "export", "format_of",
           "write"]

#: The formats, in the order ``--format`` lists them.
FORMATS = ("csv", "parquet", "npz", "json")
#: ``-o -``: standard output (the text formats only).
STDOUT = Path("-")


def format_of(path: Path | None, given: str | None) -> str:
    """The format: ``given``, else the suffix of ``path`` (csv without one); ValueError for a
    suffix of another format (``x.xlsx`` was written as CSV under that name)."""
    suffix = path.suffix.lstrip(".").lower() if path is not None else ""
    if given is not None:
        if given not in FORMATS:
            raise ValueError(f"--format {given}: choose one of {', '.join(FORMATS)}")
        if suffix in FORMATS and suffix != given and path != STDOUT:
            # (another suffix, data.txt, is the caller's choice with the format given)
            raise ValueError(f"{path}: the format {given} given for a .{suffix} file; name "
                             f"it .{given}, or leave the format out (--format / format=)")
        return given
    if suffix and suffix not in FORMATS and path != STDOUT:
        raise ValueError(f"{path}: .{suffix} is not a format export writes; name the file "
                         f".csv, .parquet, .npz or .json, or give the format "
                         f"(--format / format=)")
    return suffix or "csv"


def default_output(log: Path, what: str, fmt: str) -> Path:
    """``runs/x.mcap`` -> ``runs/x-robots.csv``: beside the log, named after the table."""
    return log.with_name(f"{log.stem}-{what}.{fmt}")


def _text(values: np.ndarray) -> list[str]:
    if values.dtype == bool:
        return ["true" if v else "false" for v in values.tolist()]
    if values.dtype.kind == "f":
        return [repr(v) for v in values.tolist()]
    return [str(v) for v in values.tolist()]


#: Characters that make csv quote a field.
_SPECIAL = re.compile(r'[,"\r\n]')


def _csv(table: Table) -> bytes:
    texts = [_text(c) for c in table.columns.values()]
    if any(_SPECIAL.search(name) for name in table.columns) or any(
            values.dtype.kind not in "fbiu" and any(map(_SPECIAL.search, text))
            for values, text in zip(table.columns.values(), texts, strict=True)):
        out = io.StringIO(newline="")
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(table.columns)
        writer.writerows(zip(*texts, strict=True))
        return out.getvalue().encode()
    # Nothing to quote (numbers, booleans, robot ids): joined, 4x faster than csv.writer.
    rows = "".join(",".join(row) + "\n" for row in zip(*texts, strict=True))
    return (",".join(table.columns) + "\n" + rows).encode()


def _parquet(table: Table) -> bytes:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise MissingExtraError("--format parquet needs pyarrow, which is not installed; "
                                "pip install 'escortctl[data]'") from None
    arrow = pa.table({name: pa.array(values) for name, values in table.columns.items()})
    arrow = arrow.replace_schema_metadata({"escortctl.units": json.dumps(table.units),
                                           "escortctl.table": table.name})
    out = io.BytesIO()
    pq.write_table(arrow, out)
    return out.getvalue()


def _npz(table: Table) -> bytes:
    out = io.BytesIO()
    np.savez_compressed(out, **table.columns)
    return out.getvalue()


def _json(table: Table) -> bytes:
    import orjson

    return orjson.dumps({name: values.tolist() for name, values in table.columns.items()})


def encode(table: Table, fmt: str) -> bytes:
    """``table`` as the bytes of a file in format ``fmt`` (one of :data:`FORMATS`)."""
    return {"csv": _csv, "parquet": _parquet, "npz": _npz, "json": _json}[fmt](table)


def export(source: Run | str | Path, output: str | Path | None = None, *,
           format: str | None = None, what: str = "robots") -> Path:
    """Write one table of a run (or of the log at ``source``) to a file.

    Parameters
    ----------
    source : Run, or path of a log (.mcap)
    output : path, optional
        Default: beside the log, ``<log name>-<what>.<format>`` (required for a run without a
        log).
    format : {"csv", "parquet", "npz", "json"}, optional
        Default: from the suffix of ``output``, else csv.
    what : {"robots", "edges", "target", "events", "summary"}
        The table (:mod:`escortctl.api.tables`).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    MissingExtraError
        Parquet without pyarrow.
    escortctl.files.SameFileError
        ``output`` is the log itself.
    escortctl.log.reader.LogError
        A log that cannot be read.
    """
    from escortctl import files
    from escortctl.api.runs import Run
    from escortctl.api.tables import TABLES

    # (the arguments checked first, in Python's words; the command line says --format, --what)
    if format is not None and format not in FORMATS:
        raise ValueError(f"format={format!r}: choose one of {', '.join(map(repr, FORMATS))}")
    if what not in TABLES:
        raise ValueError(f"what={what!r}: choose one of {', '.join(map(repr, TABLES))}")

    if not isinstance(source, Run):  # a log: as escortctl export (a log of no samples too)
        chosen, written = choose(Path(source), None if output is None else Path(output),
                                 format, what)
        write(Path(source), written, chosen, what)
        return written
    run = source
    destination = Path(output) if output is not None else None
    if run.log is not None and destination is not None:  # (said before the format, as -o)
        files.refuse_same_files([("the log", run.log)], [("-o", destination)])
    fmt = format_of(destination, format)
    if destination is None:
        if run.log is None:
            raise ValueError("export: give an output path for a run without a log")
        destination = default_output(run.log, what, fmt)  # (a link there to the log, even)
        files.refuse_same_files([("the log", run.log)], [("-o", destination)])
    data = encode(run.table(what, units=True), fmt)
    files.write_atomic(destination, data)
    return destination


# ------------------------------------------------------------------------- escortctl export


def choose(log: Path, output: Path | None, fmt: str | None, what: str) -> tuple[str, Path]:
    """The format and the destination of ``escortctl export``, checked before the log is
    read: ValueError for a table or format that is not one (or a binary format to stdout),
    :class:`escortctl.files.SameFileError` for ``-o`` the log itself."""
    from escortctl import files
    from escortctl.api.tables import TABLES

    if what not in TABLES:
        raise ValueError(f"--what {what}: choose one of {', '.join(TABLES)}")
    if output is not None and output != STDOUT:  # (-o the log: said as that first)
        files.refuse_same_files([("the log", log)], [("-o", output)])
    chosen = format_of(None if output == STDOUT else output, fmt)
    if output == STDOUT:
        if chosen not in ("csv", "json"):
            raise ValueError(f"-o -: --format {chosen} is binary; give a file to write")
        return chosen, STDOUT
    if output is not None:
        return chosen, output
    destination = default_output(log, what, chosen)  # (a link there to the log, even)
    files.refuse_same_files([("the log", log)], [("-o", destination)])
    return chosen, destination


def write(log: Path, output: Path, fmt: str, what: str) -> None:
    """Read ``log`` and write its table ``what`` to ``output`` (:data:`STDOUT`: standard
    output) in format ``fmt``."""
    import sys

    from escortctl import files
    from escortctl.api.runs import events_table, read_log, summary_events
    from escortctl.log.reader import EmptyLogError

    try:
        table = read_log(log).table(what, units=True)
    except EmptyLogError as exc:  # a run that failed before its first sample: its events say why
        if what != "events":
            raise
        table = events_table(summary_events(exc.summary), units=True)
    data = encode(table, fmt)
    if output == STDOUT:
        sys.stdout.flush()
        sys.stdout.buffer.write(data)
        sys.stdout.buffer.flush()
    else:
        files.write_atomic(output, data)
