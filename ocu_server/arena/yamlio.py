"""Strict YAML reading for arena files: duplicate keys rejected, errors carry line numbers."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from ocu_server.arena.errors import ArenaError

try:  # the C loader is ~10x faster; fall back to pure Python when libyaml is absent
    _BaseLoader: type[yaml.SafeLoader] = yaml.CSafeLoader  # type: ignore[assignment]
except AttributeError:  # pragma: no cover
    _BaseLoader = yaml.SafeLoader


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate mapping keys (PyYAML silently keeps the last one)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if isinstance(key, str | int | float | bool) and key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def read_yaml_text(path: Path) -> str:
    """The file's text, or an :class:`ArenaError` naming the file."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ArenaError(path, "file", "file not found") from None
    except IsADirectoryError:
        raise ArenaError(path, "file", "is a directory, expected a YAML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ArenaError(path, "file", f"cannot read: {exc}") from None


def load_yaml_mapping(path: Path) -> tuple[dict[str, Any], yaml.Node | None]:
    """Parse a YAML file whose top level must be a mapping.

    Returns the data and the composed node tree (used to find the line of a field).
    """
    text = read_yaml_text(path)
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader subclass
        node = yaml.compose(text, Loader=_BaseLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "yaml"
        raise ArenaError(path, where, f"malformed YAML: {exc.problem or exc}") from None
    except yaml.YAMLError as exc:
        raise ArenaError(path, "yaml", f"malformed YAML: {exc}") from None
    if data is None:
        raise ArenaError(path, "yaml", "the file is empty")
    if not isinstance(data, dict):
        raise ArenaError(path, "yaml",
                         f"the top level must be a mapping, got {type(data).__name__}")
    return data, node


def line_of(node: yaml.Node | None, loc: Sequence[str | int]) -> int | None:
    """1-based line of the deepest node reachable along ``loc`` (keys and list indices)."""
    line: int | None = None
    cur = node
    for part in loc:
        if cur is None:
            break
        line = cur.start_mark.line + 1
        nxt: yaml.Node | None = None
        if isinstance(cur, yaml.MappingNode):
            for k, v in cur.value:
                if isinstance(k, yaml.ScalarNode) and k.value == str(part):
                    nxt = v
                    break
        elif (isinstance(cur, yaml.SequenceNode) and isinstance(part, int)
              and 0 <= part < len(cur.value)):
            nxt = cur.value[part]
        cur = nxt
    if cur is not None:
        line = cur.start_mark.line + 1
    return line
