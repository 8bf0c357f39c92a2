"""The rules every command follows for the files it reads and writes.

- Inputs are regular files: anything else (a FIFO, a device, a socket, a directory) is refused
  before it is read, so a named pipe with no writer cannot block a command for ever
  (:func:`open_regular`, opened non-blocking and checked with ``fstat``, so a file swapped
  after a check is still caught).
- No output is the same file as an input or as another output of the same command: the same
  path after resolving symlinks, or the same inode (hard links included). The command refuses
  before anything is written (:func:`refuse_same_files`, raising :class:`SameFileError`, a
  usage error: exit 2).
- Small outputs (reports, baselines, schemas) are written to a temporary file beside the
  destination and renamed over it (:func:`write_atomic`), so a full disk never leaves half a
  report where an old one was.

Logs have their own writer (:mod:`escortctl.log.writer`), atomic in the same way.
"""

from __future__ import annotations

import errno
import os
import stat
from collections.abc import Iterable
from pathlib import Path
from typing import BinaryIO

#: What a path is, by its file type, for messages.
_KINDS = ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"),
          (stat.S_ISDIR, "a directory"))


class UsageError(ValueError):
    """The base of the library's usage errors (options that do not fit, a value that is not
    one, an output over an input): the command line prints the message as one line and exits
    2."""


class NotRegularError(OSError):
    """An input that is not a regular file; ``strerror`` says what it is instead."""


class SameFileError(UsageError):
    """An output that is the same file as an input or another output (a usage error)."""


def kind(mode: int) -> str:
    """'a FIFO (named pipe)', 'a directory', ... for a file mode that is not a regular file."""
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def open_regular(path: str | Path) -> BinaryIO:
    """``path`` opened for reading, if it is a regular file (a symlink to one is fine).

    Raise :class:`IsADirectoryError` for a directory, :class:`NotRegularError` (whose
    ``strerror`` is "is a FIFO (named pipe), not a regular file" and so on) for anything else
    that is not a regular file, and OSError as ``open`` does. The file is opened with
    O_NONBLOCK, so opening a FIFO that has no writer returns at once instead of waiting.
    """
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        mode = os.fstat(fd).st_mode
        if stat.S_ISDIR(mode):
            raise IsADirectoryError(errno.EISDIR, "is a directory", str(path))
        if not stat.S_ISREG(mode):
            raise NotRegularError(errno.EINVAL, f"is {kind(mode)}, not a regular file",
                                  str(path))
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_regular(path: str | Path, limit: int | None = None) -> bytes:
    """The bytes of the regular file ``path`` (at most ``limit`` + 1 of them, so that a caller
    can tell a file over its limit); errors as :func:`open_regular`."""
    with open_regular(path) as handle:
        return handle.read() if limit is None else handle.read(limit + 1)


def same_file(a: Path, b: Path) -> str:
    """How ``a`` and ``b`` are one file: "" when they are not, else a few words for the
    message ("", "through a symlink", "a hard link")."""
    try:
        if a.resolve() == b.resolve():
            # (../x and ./x name one file without a link: normpath, not resolve, tells)
            plain = (os.path.normcase(os.path.normpath(a.absolute()))
                     == os.path.normcase(os.path.normpath(b.absolute())))
            return "same" if plain else "through a symlink"
    except (OSError, RuntimeError):  # a symlink loop: compare what stat says
        pass
    try:
        sa, sb = a.stat(), b.stat()
    except (OSError, ValueError):
        return ""
    return "a hard link" if (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino) else ""


def refuse_same_files(inputs: Iterable[tuple[str, Path]],
                      outputs: Iterable[tuple[str, Path]]) -> None:
    """Raise :class:`SameFileError` when an output is the same file as an input, or as an
    earlier output. Each is ``(what, path)``: what names it in the message ("-o", "--junit",
    "the scenario"). Call it before anything is written."""
    inputs, outputs = list(inputs), list(outputs)
    for k, (what, path) in enumerate(outputs):
        for other, earlier in [*inputs, *outputs[:k]]:
            how = same_file(Path(path), Path(earlier))
            if how:
                note = "" if how == "same" else f" ({how})"
                advice = ("give each output its own file" if (other, earlier) not in inputs
                          else "write it elsewhere; nothing was written")
                raise SameFileError(f"{what} {path} is the same file as {other} {earlier}"
                                    f"{note}; {advice}")


def write_atomic(path: Path, data: str | bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file beside it, renamed into place: an
    existing file is replaced whole or not at all. A symlink is followed (its target is
    replaced, the link stays)."""
    target = path.resolve() if path.is_symlink() else path
    temporary = target.with_name(f".{target.name}.partial-{os.getpid()}")
    try:
        with temporary.open("wb") as handle:
            handle.write(data.encode() if isinstance(data, str) else data)
        temporary.replace(target)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def cache_root() -> Path | None:
    """Where escortctl keeps what is slow to redo (derivatives, the compiled engine):
    ``$ESCORTCTL_CACHE``, else ``$XDG_CACHE_HOME/escortctl``, else ``~/.cache/escortctl``;
    None without a home."""
    root = os.environ.get("ESCORTCTL_CACHE")
    if root is None:
        base = os.environ.get("XDG_CACHE_HOME") or (Path.home() / ".cache"
                                                    if Path.home().exists() else None)
        root = str(Path(base) / "escortctl") if base else None
    return Path(root) if root else None
