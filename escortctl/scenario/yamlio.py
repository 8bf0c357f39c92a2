"""Read a scenario's YAML text into plain data plus the line and column of every value.

PyYAML's ``safe_load`` is too forgiving for a file format users must trust: it keeps the last of
two duplicate keys without a word and expands aliases without bound. Here the document is
*composed* (PyYAML's node tree, which carries marks) and built by hand, so that:

- duplicate keys are errors that name both lines;
- every value's position is known, for ``FILE:LINE:COL`` messages;
- alias expansion is bounded (the "billion laughs" document is refused, not built), and an
  alias inside the collection it names (``x: &a [*a]``) is refused, not followed for ever;
- nesting is bounded (:data:`MAX_DEPTH` levels), so building never exhausts the stack;
- only safe scalar types are constructed (``SafeLoader`` semantics);
- text that is not UTF-8 (UTF-16 without a BOM, a NUL byte) is named as such, with its line
  and column.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import yaml

from escortctl.scenario.errors import FieldPath, Issue, ScenarioError

_Loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

#: Largest scenario file read, in bytes: far above any hand-written scenario.
MAX_FILE_BYTES = 16 * 1024 * 1024
#: Most values that aliases may expand to (a "billion laughs" document is refused early).
MAX_ALIAS_EXPANSION = 100_000
#: Deepest nesting of lists and mappings (a scenario needs five levels).
MAX_DEPTH = 64


@dataclass
class Document:
    """Parsed YAML data with the (line, column) of every value, both 1-based."""

    data: Any
    positions: dict[FieldPath, tuple[int, int]]
    file: str

    def locate(self, path: FieldPath) -> tuple[int | None, int | None]:
        """Position of ``path``; for a missing one, the key of its nearest present ancestor."""
        path = tuple(path)
        if path in self.positions:
            return self.positions[path]
        while path:
            path = path[:-1]
            for candidate in ((*path, "<key>"), path):
                if candidate in self.positions:
                    return self.positions[candidate]
        return None, None

    def issue(self, path: FieldPath, message: str, *, warning: bool = False) -> Issue:
        line, column = self.locate(path)
        return Issue(tuple(path), message, self.file, line, column, warning)


def _mark(node: yaml.Node) -> tuple[int, int]:
    return node.start_mark.line + 1, node.start_mark.column + 1


def _line_column(text: str, index: int) -> tuple[int, int]:
    """1-based line and column of character ``index`` of ``text``."""
    line = text.count("\n", 0, index) + 1
    return line, index - (text.rfind("\n", 0, index) + 1) + 1


def decode(raw: bytes, file: str) -> str:
    """UTF-8 text of ``raw`` (a BOM is allowed), or a one-line error.

    NUL is valid UTF-8 but never text: UTF-16 or UTF-32 without a BOM decodes "successfully"
    into characters separated by NULs, so a NUL is reported here, where the cause is known,
    with its line and column.
    """
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        column = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise ScenarioError(
            [Issue((), f"the file is not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                   f"{exc.start}); save it as UTF-8", file, line, column)]
        ) from None
    nul = text.find("\0")
    if nul >= 0:
        line, column = _line_column(text, nul)
        sample = text[nul: nul + 200]
        wide = sample.count("\0") * 3 >= len(sample)  # every other (or 3 in 4) byte is 0
        why = ("it looks like UTF-16 or UTF-32, NUL bytes between the characters" if wide
               else "it holds a NUL byte")
        raise ScenarioError([Issue((), f"the file is not UTF-8 text: {why}; save it as UTF-8",
                                   file, line, column)])
    return text


def parse(text: str, file: str = "<scenario>") -> Document:
    """Parse YAML ``text`` into a :class:`Document`; raise :class:`ScenarioError` if it is bad."""
    if len(text.encode("utf-8", "surrogatepass")) > MAX_FILE_BYTES:
        raise ScenarioError([Issue((), f"the file is larger than {MAX_FILE_BYTES} bytes", file)])
    loader = _Loader(text)
    try:
        root = loader.get_single_node()
    except yaml.reader.ReaderError as exc:  # a control character: it has a position only
        line, column = _line_column(text, exc.position)
        raise ScenarioError([Issue((), f"invalid YAML: character #x{exc.character:04x}: "
                                   f"{exc.reason}", file, line, column)]) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        context = getattr(exc, "context", None)
        message = f"invalid YAML: {problem}" + (f" ({context})" if context else "")
        line, column = (mark.line + 1, mark.column + 1) if mark is not None else (None, None)
        raise ScenarioError([Issue((), message, file, line, column)]) from None
    except RecursionError:  # the pure-Python composer, on nesting libyaml would refuse
        raise ScenarioError([Issue((), f"the file nests lists or mappings deeper than "
                                   f"{MAX_DEPTH} levels", file)]) from None
    finally:
        loader.dispose()
    if root is None:
        empty = "the file is empty" if not text.strip() else (
            "the file has no keys (only comments or blank lines)")
        raise ScenarioError([Issue((), f"{empty}; a scenario is a YAML mapping", file)])
    builder = _Builder(loader, file)
    data = builder.build(root, ())
    if builder.issues:
        raise ScenarioError(builder.issues)
    if not isinstance(data, dict):
        line, column = _mark(root)
        kind = type(data).__name__
        raise ScenarioError(
            [Issue((), f"the top level must be a mapping of keys (name:, robots:, ...), "
                   f"not a {kind}", file, line, column)]
        )
    return Document(data, builder.positions, file)


def parse_value(text: str, file: str, where: str) -> Any:
    """The YAML value ``text`` of a ``--set`` (any type, not only a mapping), built with the
    same bounds as a file; raise :class:`ScenarioError` naming ``where``."""
    loader = _Loader(text)
    try:
        root = loader.get_single_node()
    except (yaml.YAMLError, RecursionError):
        raise ScenarioError([Issue((), f"{where}: the value is not valid YAML", file)]) from None
    finally:
        loader.dispose()
    if root is None:
        return None
    builder = _Builder(loader, file)
    try:
        data = builder.build(root, ())
    except ScenarioError as exc:
        builder.issues = exc.issues
    if builder.issues:
        raise ScenarioError([Issue((), f"{where}: {builder.issues[0].message}", file)])
    return data


class _Builder:
    """Turn composed nodes into Python data, recording positions and collecting problems."""

    def __init__(self, loader: Any, file: str) -> None:
        self.loader = loader
        self.file = file
        self.positions: dict[FieldPath, tuple[int, int]] = {}
        self.issues: list[Issue] = []
        self.seen: set[int] = set()
        self.open: set[int] = set()  # the collections being built, from the root down
        self.repeats = 0

    def build(self, node: yaml.Node, path: FieldPath) -> Any:
        if id(node) in self.open:  # an alias inside the collection it names
            line, column = _mark(node)
            raise ScenarioError([Issue(path, "this alias refers to a list or mapping that "
                                       "contains it (the value would be infinite); write the "
                                       "value out", self.file, line, column)])
        if len(self.open) >= MAX_DEPTH:
            line, column = _mark(node)
            raise ScenarioError([Issue(path[:2], f"nested deeper than {MAX_DEPTH} levels; a "
                                       "scenario needs a handful", self.file, line, column)])
        if id(node) in self.seen:  # reached again through an alias
            self.repeats += 1
            if self.repeats > MAX_ALIAS_EXPANSION:
                line, column = _mark(node)
                raise ScenarioError([Issue((), f"aliases expand to more than "
                                           f"{MAX_ALIAS_EXPANSION} values (a \"billion laughs\" "
                                           "document?); write the values out", self.file, line,
                                           column)])
        else:
            self.seen.add(id(node))
        self.positions.setdefault(path, _mark(node))
        if isinstance(node, yaml.ScalarNode):
            try:
                return self.loader.construct_object(node, deep=True)
            except (yaml.YAMLError, ValueError, TypeError, OverflowError) as exc:
                line, column = _mark(node)
                self.issues.append(Issue(path, f"bad value: {getattr(exc, 'problem', exc)}",
                                         self.file, line, column))
                return None
        standard = "tag:yaml.org,2002:seq" if isinstance(node, yaml.SequenceNode) else (
            "tag:yaml.org,2002:map")
        if node.tag != standard:
            line, column = _mark(node)
            self.issues.append(Issue(path, f"could not determine a constructor for the tag "
                                     f"{node.tag!r}; remove it", self.file, line, column))
            return None
        self.open.add(id(node))
        try:
            if isinstance(node, yaml.SequenceNode):
                return [self.build(item, (*path, k)) for k, item in enumerate(node.value)]
            return self._mapping(node, path)
        finally:
            self.open.discard(id(node))

    def _mapping(self, node: yaml.MappingNode, path: FieldPath) -> dict[Any, Any]:
        out: dict[Any, Any] = {}
        first_seen: dict[Any, int] = {}
        for key_node, value_node in node.value:
            line, column = _mark(key_node)
            if key_node.tag == "tag:yaml.org,2002:merge":
                self.issues.append(Issue(path, "merge keys (<<) are not supported; write the "
                                         "keys out", self.file, line, column))
                continue
            if not isinstance(key_node, yaml.ScalarNode):
                self.issues.append(Issue(path, "a key must be a plain value, not a list or "
                                         "mapping", self.file, line, column))
                continue
            try:
                key = self.loader.construct_object(key_node)
            except (yaml.YAMLError, ValueError, TypeError, OverflowError) as exc:
                self.issues.append(Issue(path, f"bad key: {getattr(exc, 'problem', exc)}",
                                         self.file, line, column))
                continue
            if not isinstance(key, str | int | float | bool) or key is None:
                key = str(key)
            if key in first_seen:
                self.issues.append(Issue((*path, str(key)),
                                         f"duplicate key (first given on line "
                                         f"{first_seen[key]}); keep one", self.file, line, column))
                continue
            first_seen[key] = line
            child = (*path, str(key))
            # A block list or mapping starts on the next line; its key names it better.
            block = isinstance(value_node, yaml.CollectionNode) and not value_node.flow_style
            self.positions[child] = (line, column) if block else _mark(value_node)
            self.positions.setdefault((*child, "<key>"), (line, column))
            out[key] = self.build(value_node, child)
        return out
