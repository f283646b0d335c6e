"""Reading a problem file's YAML: plain YAML only (no aliases, no tags but the implicit
ones), at most ``MAX_NODES`` nodes, each value with the line of its key.

A module of its own so that a solve read from its parse snapshot (toc_cli.model.problem)
imports no yaml."""

from __future__ import annotations

import copy
import functools
from typing import Any

import yaml

from ..errors import InputError

#: Most YAML nodes accepted in one file.
MAX_NODES = 100_000


class _NoAliasLoader(yaml.SafeLoader):
    """SafeLoader that refuses aliases (no "billion laughs") and caps size."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            ev = self.peek_event()
            raise InputError("", f"YAML aliases are not allowed (line {ev.start_mark.line + 1})")
        self._toc_count = getattr(self, "_toc_count", 0) + 1
        if self._toc_count > MAX_NODES:
            raise InputError("", f"file has more than {MAX_NODES} YAML nodes")
        return super().compose_node(parent, index)


#: The only YAML tags a problem file may use (the implicit ones of plain YAML).
_TAGS = {f"tag:yaml.org,2002:{t}" for t in ("str", "int", "float", "bool", "null", "map", "seq")}
#: Characters of a refused YAML tag quoted in the error (a tag can be arbitrarily long).
_TAG_SHOWN = 60


def _to_python(loader, node, path: str, lines: dict[str, int]):
    lines.setdefault(path, node.start_mark.line + 1)
    if node.tag not in _TAGS:
        tag = node.tag.replace("tag:yaml.org,2002:", "!!")
        raise InputError(path, f"YAML tag {tag[:_TAG_SHOWN]} is not allowed", node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        out: dict[str, Any] = {}
        for knode, vnode in node.value:
            if not isinstance(knode, yaml.ScalarNode):
                raise InputError(path, "mapping keys must be plain names", knode.start_mark.line + 1)
            key = str(loader.construct_object(knode))
            sub = f"{path}.{key}" if path else key
            if key in out:
                raise InputError(sub, "duplicate key", knode.start_mark.line + 1)
            lines[sub] = knode.start_mark.line + 1
            out[key] = _to_python(loader, vnode, sub, lines)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_to_python(loader, v, f"{path}.{i}", lines) for i, v in enumerate(node.value)]
    return loader.construct_object(node)


def load_yaml_text(text: str) -> tuple[Any, dict[str, int]]:
    """Parse YAML text without aliases; return (data, {dotted key: line}).

    The last texts' parses are kept (a sweep parses the same file and the same override
    values at every point); each call gets its own copy."""
    data, lines = _parsed(text)
    return copy.deepcopy(data), dict(lines)


@functools.lru_cache(maxsize=64)
def _parsed(text: str) -> tuple[Any, dict[str, int]]:
    lines: dict[str, int] = {}
    loader = _NoAliasLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            raise InputError("", "file is empty")
        data = _to_python(loader, node, "", lines)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise InputError("", f"not valid YAML: {where}{problem}") from None
    except RecursionError:
        raise InputError("", "YAML is nested too deeply") from None
    finally:
        loader.dispose()
    return data, lines
