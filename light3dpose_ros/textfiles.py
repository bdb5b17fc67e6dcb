"""YAML and JSON text read strictly: a key given twice in one mapping is an error, not the last
one kept silently (PyYAML and json keep the last), so a camera or option written twice is found.

Every YAML/JSON reader of the package reads through these (configs, calibrations, camera_info
files, bag metadata, detection lines, ground truth)."""

from __future__ import annotations

import json
from typing import Any

import yaml


class _UniqueKeyLoader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses a key given twice in one mapping (YAML itself forbids it)."""


def _unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> Any:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            dup = key in seen
            seen.add(key)
        except TypeError:
            continue
        if dup:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (a camera name given twice?)", key_node.start_mark
            )
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def _json_unique(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r} (a camera name given twice?)")
        out[key] = value
    return out


def yaml_error_line(exc: yaml.YAMLError) -> str:
    """A YAML error in one line: the problem and where (PyYAML's text spans several lines)."""
    problem = getattr(exc, "problem", None)
    mark = getattr(exc, "problem_mark", None)
    if problem is None:
        return " ".join(str(exc).split())
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return f"{problem}{where}"


def load_yaml_unique(text: str) -> Any:
    """yaml.safe_load, refusing duplicate keys (yaml.YAMLError)."""
    return yaml.load(text, Loader=_UniqueKeyLoader)


def load_json_unique(text: str) -> Any:
    """json.loads, refusing duplicate keys (ValueError; json.JSONDecodeError for bad text)."""
    return json.loads(text, object_pairs_hook=_json_unique)
