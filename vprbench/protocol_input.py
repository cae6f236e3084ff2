"""Bounded reading of protocol text: every bad input is one short ``ProtocolError`` line.

A protocol file (and every ``--set`` value) goes through :func:`read_text` and
:func:`load_yaml`, which refuse, each with a message naming the file and the place:

- a file over :data:`MAX_BYTES` (checked before reading it);
- bytes that are not UTF-8 (the byte offset and line of the first bad byte);
- nesting deeper than :data:`MAX_DEPTH` (checked while composing, before Python's
  recursion limit is anywhere near);
- YAML aliases that expand to more than :data:`MAX_NODES` nodes (the "billion laughs"
  bomb: the expanded size is counted on the node graph, in time linear in the file);
- duplicate keys in any mapping (the key and both lines; YAML keeps the last silently);
- values that are not plain data (a ``!!binary``, ``!!set``, timestamps, non-string
  keys) or not finite numbers (``.nan``, ``.inf``): a protocol is JSON-like data.

An alias is returned as a copy of its anchor, never the same object, so an override
of one place changes only that place.

No message quotes more than a short excerpt of the input
(:func:`vprbench.errors.excerpt`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml
from yaml.nodes import MappingNode, Node, SequenceNode

from vprbench.errors import ProtocolError, excerpt

__all__ = ["MAX_BYTES", "MAX_DEPTH", "MAX_NODES", "load_yaml", "read_text"]

#: Largest protocol file read (the shipped ones are a few kB).
MAX_BYTES = 1 << 20
#: Deepest nesting of mappings and lists (the schema itself needs about 6).
MAX_DEPTH = 32
#: Most nodes a document may hold once its aliases are expanded.
MAX_NODES = 100_000


def read_text(path: Path, source: str) -> str:
    """The UTF-8 text of ``path``, refusing huge or non-UTF-8 files with one line."""
    try:
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise ProtocolError(
                f"{source}: the file has {size} bytes, more than the {MAX_BYTES} bytes a protocol "
                "may have"
            )
        if not path.is_file():
            raise ProtocolError(f"{source}: not a regular file")
        with path.open("rb") as fh:
            data = fh.read(MAX_BYTES + 1)
    except FileNotFoundError:
        raise ProtocolError(f"{source}: no such protocol file") from None
    except OSError as exc:
        raise ProtocolError(f"{source}: cannot read: {exc.strerror}") from None
    if len(data) > MAX_BYTES:  # grew while we looked
        raise ProtocolError(f"{source}: more than the {MAX_BYTES} bytes a protocol may have")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ProtocolError(
            f"{source}: not UTF-8 text: byte 0x{data[exc.start]:02x} at byte offset "
            f"{exc.start} (line {line}) {exc.reason}; save the file as UTF-8"
        ) from None


class _BoundedLoader(yaml.SafeLoader):
    """SafeLoader with a depth limit, duplicate-key errors and no timestamp type."""

    source = "<protocol>"

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Node | None, index: Any) -> Node:
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise ProtocolError(
                    f"{self.source}: line {mark.line + 1}: nested deeper than {MAX_DEPTH} levels"
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue  # "<<: *base" merges; explicit keys may override merged ones
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            try:
                first = seen.get(key)
            except TypeError:
                continue  # unhashable: SafeLoader's own error names it
            if first is not None:
                raise ProtocolError(
                    f"{self.source}: line {line}: duplicate key '{excerpt(key)}' "
                    f"(first on line {first})"
                )
            seen[key] = line
        return super().construct_mapping(node, deep=deep)


# Dates stay strings: a protocol is JSON-like data, and hashing a datetime fails.
_BoundedLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag != "tag:yaml.org,2002:timestamp"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}


def _expanded_size(root: Node, source: str) -> int:
    """Nodes of the document with every alias expanded, counted without expanding."""
    size: dict[int, int] = {}
    open_: set[int] = set()  # nodes whose subtree is being walked: the current ancestors
    # Post-order walk with an explicit stack; an alias is the same node object twice.
    stack: list[tuple[Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        if id(node) in size:
            continue
        children: list[Node] = []
        if isinstance(node, SequenceNode):
            children = list(node.value)
        elif isinstance(node, MappingNode):
            children = [n for pair in node.value for n in pair]
        if done or not children:
            total = 1 + sum(size.get(id(c), 0) for c in children)
            size[id(node)] = total
            open_.discard(id(node))
            if total > MAX_NODES:
                raise ProtocolError(
                    f"{source}: line {node.start_mark.line + 1}: YAML aliases expand to more "
                    f"than {MAX_NODES} values (an alias bomb?)"
                )
            continue
        if any(id(c) in open_ for c in children) or id(node) in open_:
            raise ProtocolError(
                f"{source}: line {node.start_mark.line + 1}: a YAML alias refers to a "
                "collection that contains it (a recursive value)"
            )
        open_.add(id(node))
        stack.append((node, True))
        stack.extend((c, False) for c in children if id(c) not in size)
    return size[id(root)]


def _check_plain(value: Any, source: str, path: str = "") -> None:
    """JSON-like data only: str keys; str, int, finite float, bool, None, lists, dicts."""
    where = path or "<root>"
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                raise ProtocolError(
                    f"{source}: {where}: key {excerpt(key)} is not a string (quote it)"
                )
            _check_plain(item, source, f"{path}.{key}" if path else key)
    elif isinstance(value, list):
        for i, item in enumerate(value):
            _check_plain(item, source, f"{path}.{i}" if path else str(i))
    elif isinstance(value, float):
        if not math.isfinite(value):
            raise ProtocolError(f"{source}: {where}: {value} is not a finite number")
    elif not (value is None or isinstance(value, (str, int, bool))):
        raise ProtocolError(
            f"{source}: {where}: a {type(value).__name__} value is not plain data "
            "(strings, numbers, booleans, lists and mappings)"
        )


def load_yaml(text: str, source: str) -> Any:
    """Parse ``text`` as one YAML document within the limits of this module."""
    if len(text) > MAX_BYTES:
        raise ProtocolError(f"{source}: more than the {MAX_BYTES} characters a protocol may have")
    loader: _BoundedLoader | None = None
    try:
        loader = _BoundedLoader(text)  # the reader checks the first characters already
        loader.source = source
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded_size(node, source)
        value = loader.construct_document(node)
    except ProtocolError:
        raise
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark else ""
        problem = getattr(exc, "problem", None)
        why = f": {excerpt(problem, 80)}" if problem else ""
        raise ProtocolError(f"{source}: not valid YAML{where}{why}") from None
    except (ValueError, TypeError, OverflowError, RecursionError) as exc:
        # e.g. an integer of more digits than Python converts
        raise ProtocolError(f"{source}: unreadable value: {excerpt(str(exc), 80)}") from None
    finally:
        if loader is not None:
            loader.dispose()
    _check_plain(value, source)
    return _unshared(value)


def _unshared(value: Any) -> Any:
    """A copy in which no mapping or list appears twice: a YAML alias (``fine: *stage``)
    is the same object as its anchor, so a ``--set`` of one would change both."""
    if isinstance(value, dict):
        return {key: _unshared(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_unshared(item) for item in value]
    return value
