"""Scenario documents: YAML read safely, within limits, or one `ScenarioError`.

Safe-loaded (no Python objects), at most `MAX_BYTES`, nested at most `MAX_DEPTH` levels, at
most `MAX_ALIASES` aliases and `MAX_NODES` nodes counted with every alias expanded (an alias
bomb fails at once), no duplicate keys (named with their path and lines), UTF-8 text only.
"""

from __future__ import annotations

import stat
from pathlib import Path
from typing import Any

import yaml
from yaml.events import AliasEvent
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from platoon.errors import ScenarioError
from platoon.scenario.schema import join

MAX_BYTES = 1 << 20  #: 1 MiB; a scenario is a few KiB
MAX_DEPTH = 32  #: nesting levels (a scenario uses four)
MAX_ALIASES = 100
MAX_NODES = 100_000  #: nodes with aliases expanded
_MERGE_TAG = "tag:yaml.org,2002:merge"


class _LimitError(yaml.MarkedYAMLError):
    """A document beyond one of the limits."""


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, counting depth, aliases and (expanded) nodes as it composes."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._nodes = 0
        self._aliases = 0
        self._expanded: dict[str, int] = {}  # anchor -> nodes under it, aliases expanded

    def _limit(self, problem: str) -> _LimitError:
        event: Any = self.peek_event()  # type: ignore[no-untyped-call]
        return _LimitError(problem=problem, problem_mark=event.start_mark)

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        event: Any = self.peek_event()  # type: ignore[no-untyped-call]
        if isinstance(event, AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                raise self._limit(f"more than {MAX_ALIASES} aliases")
            self._count(self._expanded.get(str(event.anchor), 1))
            return super().compose_node(parent, index)
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise self._limit(f"nested deeper than {MAX_DEPTH} levels")
        before = self._nodes
        self._count(1)
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        anchor = getattr(event, "anchor", None)
        if anchor is not None:
            self._expanded[str(anchor)] = self._nodes - before
        return node

    def _count(self, nodes: int) -> None:
        self._nodes += nodes
        if self._nodes > MAX_NODES:
            raise self._limit(f"more than {MAX_NODES} values with aliases expanded")


def _line(node: Node) -> int:
    return int(node.start_mark.line) + 1


def _check_duplicate_keys(root: Node) -> None:
    """Refuse a mapping that repeats a key (YAML would silently keep the last one)."""
    stack: list[tuple[Node, str]] = [(root, "")]
    seen_nodes: set[int] = set()
    while stack:
        node, path = stack.pop()
        if id(node) in seen_nodes:
            continue
        seen_nodes.add(id(node))
        if isinstance(node, MappingNode):
            first: dict[tuple[str, str], Node] = {}
            for key, value in node.value:
                if isinstance(key, ScalarNode) and key.tag != _MERGE_TAG:
                    where = join(path, key.value)
                    earlier = first.setdefault((key.tag, key.value), key)
                    if earlier is not key:
                        raise ScenarioError(
                            where, f"duplicate key (lines {_line(earlier)} and {_line(key)})"
                        )
                    stack.append((value, where))
                else:
                    stack.append((value, path))
        elif isinstance(node, SequenceNode):
            stack.extend((item, f"{path}[{i}]") for i, item in enumerate(node.value))


def _clip(text: str, limit: int = 80) -> str:
    """A parser's message on one line, at most `limit` characters, control characters escaped."""
    text = " ".join(text.split())
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text[: limit + 1])
    return text if len(text) <= limit else text[: limit - 3] + "..."


def parse_text(data: bytes | str, where: str) -> Any:
    """The document in `data` (a file's bytes or text), or `ScenarioError(where, ...)`."""
    if isinstance(data, bytes):
        if len(data) > MAX_BYTES:
            raise ScenarioError(where, f"too large: over {MAX_BYTES >> 10} KiB")
        nul = data.find(b"\x00")
        if nul >= 0:
            raise ScenarioError(where, f"not a text file (a NUL byte at offset {nul})")
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ScenarioError(
                where,
                f"not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
                "save it as UTF-8",
            ) from None
    else:
        text = data
    if len(text) > MAX_BYTES:
        raise ScenarioError(where, f"too large: over {MAX_BYTES >> 10} KiB")
    loader: _Loader | None = None
    try:
        loader = _Loader(text.removeprefix("\ufeff"))  # checks for unprintable characters
        root = loader.get_single_node()
        if root is None:
            return None
        _check_duplicate_keys(root)
        return loader.construct_document(root)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        at = f" at line {mark.line + 1}" if mark is not None else ""
        if isinstance(exc, _LimitError):
            raise ScenarioError(where, f"{exc.problem}{at}") from None
        problem = _clip(str(exc.problem or exc.context or ""))
        raise ScenarioError(where, f"not valid YAML{at}: {problem}") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(where, f"not valid YAML: {_clip(str(exc))}") from None
    except RecursionError:
        raise ScenarioError(where, "nested too deeply") from None
    except (ValueError, TypeError, OverflowError) as exc:  # e.g. an int of 5,000 digits
        raise ScenarioError(where, f"not valid YAML: {_clip(str(exc))}") from None
    finally:
        if loader is not None:
            loader.dispose()


def read(path: str | Path) -> Any:
    """The document of a scenario file (a regular file of at most `MAX_BYTES`)."""
    p = Path(path)
    where = str(p)
    try:
        if not stat.S_ISREG(p.stat().st_mode):
            raise ScenarioError(where, "cannot read: not a regular file")
        with p.open("rb") as stream:
            data = stream.read(MAX_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(where, f"cannot read: {exc.strerror or exc}") from None
    except ValueError as exc:  # a NUL in the path
        raise ScenarioError(where, f"cannot read: {exc}") from None
    return parse_text(data, where)
