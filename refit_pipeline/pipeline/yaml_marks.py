"""Reading YAML within limits, with the source mark of every key: for configs.

:func:`compose` turns a YAML text into Python data plus ``{key path: (line, col)}``, so
that every later error can name ``file:line:col``. A hostile file is a ConfigError like any
other: the text is bounded (MAX_CONFIG_BYTES), the node graph is counted as it would be
expanded (MAX_NODES, MAX_DEPTH, no alias cycles) before anything is built, and only
scalars are ever constructed. Merge keys (``<<``) follow the YAML merge spec.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from refit_pipeline.errors import ConfigError

__all__ = ["MAX_CONFIG_BYTES", "MAX_NODES", "MAX_DEPTH", "Loc", "Marks", "compose", "read_text", "read_yaml",
           "dotted"]


#: Largest config file read, in bytes: far above any real config (a few hundred lines) and
#: above one generated up to the node limit below. Bounds the memory and parse time of
#: anything handed to the tool, even /dev/zero (figures: docs/BENCHMARKS.md, "Config limits").
MAX_CONFIG_BYTES = 2 * 1024 * 1024

#: Largest number of YAML nodes after every alias is expanded (each mapping, sequence and
#: scalar counts one, an alias counts its anchor's whole subtree): thousands of garments fit,
#: while a "billion laughs" (aliases of aliases) reaches 10^9 from a few hundred bytes and is
#: refused while composing, before anything is expanded.
MAX_NODES = 100_000

#: Deepest nesting of mappings and sequences, aliases expanded. A real config nests a few
#: levels; composing and walking recurse a few frames per level, and 100 levels keep them far
#: below Python's recursion limit.
MAX_DEPTH = 100

Loc = tuple[Any, ...]

_MERGE_TAG = "tag:yaml.org,2002:merge"
_VALUE_TAG = "tag:yaml.org,2002:value"


class Marks(dict):
    """{key path tuple: (line, column)} (1-based) for every mapping key and sequence item."""


def _at(filename: str, mark: Any) -> str:
    """``file:line:col`` of a PyYAML mark (0-based inside), or ``file:1:1`` without one."""
    return f"{filename}:{mark.line + 1}:{mark.column + 1}" if mark is not None else f"{filename}:1:1"


_PATH_SHOWN = 12  # key path segments a refusal shows (the path of a deeply nested node is long)


class _Open:
    """A mapping or sequence whose events are being counted."""

    __slots__ = ("anchor", "mapping", "segment", "start", "height", "children", "key")

    def __init__(self, anchor: str | None, mapping: bool, segment: Any, start: int):
        self.anchor = anchor
        self.mapping = mapping
        self.segment = segment  # its key or index in its parent
        self.start = start  # expanded node count before it
        self.height = 1  # levels of nesting in it, aliases expanded
        self.children = 0  # events of its direct children so far (keys and values of a mapping)
        self.key: Any = "?"  # the key text of a mapping's current value


class _Bounds:
    """Counts a YAML event stream as it would be expanded, and refuses what exceeds the limits.

    Every scalar and collection counts one node; an alias counts its anchor's expanded size
    and nests its anchor's height below the alias. An alias to an anchor whose collection
    is still open is a cycle. Refusals raise :class:`ConfigError` at the offending event,
    naming its key path. Counting is cheap: nothing is built or expanded.
    """

    def __init__(self, filename: str):
        self.filename = filename
        self.total = 0
        self.open: list[_Open] = []
        self.anchors: dict[str, _Open | tuple[int, int]] = {}  # open collection, or (size, height)

    def feed(self, event: yaml.Event) -> None:
        if isinstance(event, yaml.CollectionEndEvent):
            self._close(event)
        elif isinstance(event, (yaml.ScalarEvent, yaml.AliasEvent, yaml.CollectionStartEvent)):
            segment = self._child_segment(event)
            if isinstance(event, yaml.AliasEvent):
                self._alias(event, segment)
            elif isinstance(event, yaml.ScalarEvent):
                self._count(event, segment, 1, 0)
                if event.anchor is not None:
                    self.anchors[event.anchor] = (1, 0)
            else:
                self._start(event, segment)

    def _child_segment(self, event: yaml.Event) -> Any:
        """The key path segment of the next child of the innermost open collection."""
        if not self.open:
            return None
        top = self.open[-1]
        index, top.children = top.children, top.children + 1
        if not top.mapping:
            return index
        if index % 2 == 0:  # a key: its text also names the value that follows
            top.key = event.value if isinstance(event, yaml.ScalarEvent) else "?"
        return top.key

    def _start(self, event: yaml.Event, segment: Any) -> None:
        if len(self.open) >= MAX_DEPTH:
            self._refuse(event, segment, f"nested deeper than {MAX_DEPTH} levels")
        self._count(event, segment, 1, 0)
        frame = _Open(event.anchor, isinstance(event, yaml.MappingStartEvent), segment, self.total - 1)
        self.open.append(frame)
        if event.anchor is not None:
            self.anchors[event.anchor] = frame

    def _close(self, event: yaml.Event) -> None:
        frame = self.open.pop()
        if frame.anchor is not None and self.anchors.get(frame.anchor) is frame:
            self.anchors[frame.anchor] = (self.total - frame.start, frame.height)
        if self.open:
            self.open[-1].height = max(self.open[-1].height, frame.height + 1)

    def _alias(self, event: yaml.AliasEvent, segment: Any) -> None:
        target = self.anchors.get(event.anchor)
        if isinstance(target, _Open):
            self._refuse(event, segment, f"alias *{event.anchor} refers to a collection that contains it (a cycle)")
        if target is not None:  # an undefined alias is the composer's error to report
            self._count(event, segment, *target)

    def _count(self, event: yaml.Event, segment: Any, size: int, height: int) -> None:
        """Add a child of ``size`` nodes nesting ``height`` levels below the innermost collection."""
        self.total += size
        if self.total > MAX_NODES:
            self._refuse(event, segment, f"more than {MAX_NODES} YAML nodes once aliases are expanded")
        if len(self.open) + height > MAX_DEPTH:
            self._refuse(event, segment, f"nested deeper than {MAX_DEPTH} levels once aliases are expanded")
        if self.open:
            self.open[-1].height = max(self.open[-1].height, height + 1)

    def _refuse(self, event: yaml.Event, segment: Any, what: str) -> None:
        path = [f.segment for f in self.open[1:]] + ([segment] if self.open else [])
        shown = dotted(tuple(path[:_PATH_SHOWN])) + ("..." if len(path) > _PATH_SHOWN else "")
        raise ConfigError(f"{_at(self.filename, event.start_mark)}: {shown}: config too large or too deep: {what}")


class _BoundedLoader(yaml.SafeLoader):
    """A SafeLoader that counts every event it composes with :class:`_Bounds`.

    Each event is counted as the composer takes it, before the composer recurses into it,
    so composing never nests deeper than MAX_DEPTH (and never expands an alias).
    """

    def __init__(self, text: str, filename: str):
        super().__init__(text)
        self.bounds = _Bounds(filename)

    def get_event(self) -> yaml.Event:
        event = super().get_event()
        self.bounds.feed(event)
        return event


def _prescan(text: str, filename: str) -> None:
    """Refuse an oversized or cyclic document fast, from libyaml's event stream (if installed).

    Pure-Python parsing would take seconds to reach MAX_NODES; libyaml gives the same events
    many times faster. Its syntax errors are left for the composer,
    which reports them in its own words and counts with the same limits.
    """
    if not getattr(yaml, "__with_libyaml__", False):
        return
    parser = yaml.CSafeLoader(text)
    bounds = _Bounds(filename)
    try:
        while (event := parser.get_event()) is not None:
            bounds.feed(event)
            if isinstance(event, yaml.DocumentEndEvent):  # the composer reads one document only
                return
    except yaml.YAMLError:
        return
    finally:
        parser.dispose()


def read_text(path: Path, display: str) -> str:
    """The config's text (UTF-8, newlines normalised as text mode does), at most MAX_CONFIG_BYTES."""
    try:
        with path.open("rb") as fh:
            raw = fh.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"{display}: cannot read config: {exc.strerror or exc}") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(f"{display}: cannot read config: larger than {MAX_CONFIG_BYTES} bytes "
                          "(a config is a few hundred lines)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = exc.object[:exc.start].count(b"\n") + 1
        raise ConfigError(f"{display}:{line}: cannot read config: not UTF-8 text "
                          f"(byte 0x{exc.object[exc.start]:02x})") from None
    return text.replace("\r\n", "\n").replace("\r", "\n")


def _compose_node(text: str, filename: str) -> tuple[yaml.Node | None, _BoundedLoader]:
    """The YAML document's node graph (aliases shared, not expanded), within the limits above."""
    _prescan(text, filename)
    try:
        loader = _BoundedLoader(text, filename)
    except yaml.reader.ReaderError as exc:  # a control character: checked before parsing starts
        line = text.count("\n", 0, exc.position) + 1
        col = exc.position - (text.rfind("\n", 0, exc.position) + 1) + 1
        raise ConfigError(f"{filename}:{line}:{col}: invalid YAML: unacceptable character "
                          f"#x{exc.character:04x}") from None
    try:
        return loader.get_single_node(), loader
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = _at(filename, mark) if mark else filename
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{where}: invalid YAML: {problem}") from None
    except RecursionError:  # cannot happen within MAX_DEPTH; kept so it is never an internal error
        raise ConfigError(f"{_at(filename, loader.get_mark())}: config too large or too deep: "
                          "nested too deeply") from None
    finally:
        loader.dispose()


class _Builder:
    """Python data and source marks from a composed (and bounded) node graph.

    Mapping keys must be scalars and unique. YAML merge keys (``<<: *a`` or
    ``<<: [*a, *b]``) follow the merge spec: explicit keys override merged ones, and of the
    merged mappings the first listed wins; merged keys take the place of the ``<<`` key.
    """

    def __init__(self, loader: _BoundedLoader, filename: str):
        self.loader = loader
        self.filename = filename
        self.marks = Marks()
        self._pairs: dict[int, dict[Any, tuple[yaml.Node, yaml.Node]]] = {}  # id(mapping) -> its pairs

    def build(self, n: yaml.Node, path: Loc) -> Any:
        self.marks.setdefault(path, (n.start_mark.line + 1, n.start_mark.column + 1))
        if isinstance(n, yaml.MappingNode):
            out: dict[Any, Any] = {}
            for key, (k, v) in self.pairs(n, path).items():
                self.marks[path + (key,)] = (k.start_mark.line + 1, k.start_mark.column + 1)
                out[key] = self.build(v, path + (key,))
            return out
        if isinstance(n, yaml.SequenceNode):
            return [self.build(v, path + (i,)) for i, v in enumerate(n.value)]
        return self.scalar(n, path)

    def pairs(self, n: yaml.MappingNode, path: Loc) -> dict[Any, tuple[yaml.Node, yaml.Node]]:
        """{key: (key node, value node)} of a mapping, merge keys resolved (cached per node)."""
        if id(n) in self._pairs:
            return self._pairs[id(n)]
        entries = [(k, v, None if k.tag == _MERGE_TAG else self.key(k, path)) for k, v in n.value]
        explicit: dict[Any, tuple[yaml.Node, yaml.Node]] = {}
        for k, v, key in entries:
            if k.tag == _MERGE_TAG:
                continue
            if key in explicit:
                self.fail(k, path + (key,), "duplicate key")
            explicit[key] = (k, v)
        merges = [k for k, _, _ in entries if k.tag == _MERGE_TAG]
        if len(merges) > 1:
            self.fail(merges[1], path + ("<<",), "duplicate key")
        out: dict[Any, tuple[yaml.Node, yaml.Node]] = {}
        for k, v, key in entries:
            if k.tag != _MERGE_TAG:
                out[key] = explicit[key]
                continue
            for source in self.merge_sources(v, path + ("<<",)):
                for key, kv in self.pairs(source, path).items():
                    if key not in explicit:
                        out.setdefault(key, kv)
        self._pairs[id(n)] = out
        return out

    def merge_sources(self, v: yaml.Node, path: Loc) -> list[yaml.MappingNode]:
        """The mappings a ``<<`` value merges, in precedence order."""
        sources = v.value if isinstance(v, yaml.SequenceNode) else [v]
        for s in sources:
            if not isinstance(s, yaml.MappingNode):
                self.fail(s, path, "a merge key (<<) takes a mapping or a list of mappings")
        return sources

    def key(self, k: yaml.Node, path: Loc) -> Any:
        """A mapping key's value; only plain scalars (text, numbers, booleans) are keys."""
        if not isinstance(k, yaml.ScalarNode):  # never construct a (possibly huge) complex key
            self.fail(k, path, "mapping keys must be scalars")
        if k.tag == _VALUE_TAG:  # a plain `=` key is text, as PyYAML's own mappings take it
            k.tag = "tag:yaml.org,2002:str"
        key = self.scalar(k, path)
        if not isinstance(key, (str, int, float, bool)):
            self.fail(k, path, "mapping keys must be scalars")
        return key

    def scalar(self, n: yaml.ScalarNode, path: Loc) -> Any:
        try:
            return self.loader.construct_object(n, deep=True)
        except (yaml.YAMLError, ValueError, OverflowError) as exc:  # bad tag, int of 5000 digits...
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            self.fail(n, path, f"invalid value: {problem}")

    def fail(self, n: yaml.Node, path: Loc, what: str) -> None:
        raise ConfigError(f"{_at(self.filename, n.start_mark)}: {dotted(path)}: {what}")


def compose(text: str, filename: str) -> tuple[Any, Marks]:
    """Python data of a YAML config and the source marks of its keys, within the limits above."""
    node, loader = _compose_node(text, filename)
    if node is None:
        raise ConfigError(f"{filename}: empty config")
    builder = _Builder(loader, filename)
    try:
        return builder.build(node, ()), builder.marks
    except RecursionError:  # cannot happen within MAX_DEPTH; kept so it is never an internal error
        raise ConfigError(f"{filename}:1:1: config too large or too deep: nested too deeply") from None


def read_yaml(path: str | Path) -> Any:
    """A YAML file's data, read with the limits and rules of configs (no schema check).

    For tools that only peek into a config (shell completion).

    Raises
    ------
    ConfigError
        Unreadable, too large or too deep, or invalid YAML.
    """
    path = Path(path)
    return compose(read_text(path, str(path)), str(path))[0]


def dotted(loc: Loc) -> str:
    """``a.b[0].c``; control characters in a key shown as ``\\xNN`` (an error stays one line)."""
    parts: list[str] = []
    for seg in loc:
        if isinstance(seg, int):
            parts.append(f"[{seg}]")
        else:
            text = "".join(f"\\x{ord(c):02x}" if ord(c) < 0x20 or ord(c) == 0x7F else c for c in str(seg))
            parts.append(("." if parts else "") + text)
    return "".join(parts) or "<root>"
