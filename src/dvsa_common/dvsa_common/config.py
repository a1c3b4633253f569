"""Reading the ROS parameter YAML files outside ROS (tests, benchmarks, the orchestrator).

Nodes get the same values from rcl (``--params-file``); this module applies the same matching
for the patterns the project uses: ``/**``, ``/**/<node>``, ``<node>`` and ``/<ns>/<node>``.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

import yaml

from .errors import ConfigError
from .names import NAMESPACE


def config_dir() -> Path:
    """The project's ``config/`` folder: ``$DVSA_CONFIG_DIR``, else the source tree's."""
    env = os.environ.get("DVSA_CONFIG_DIR")
    if env:
        return Path(env)
    for parent in Path(__file__).resolve().parents:
        if (parent / "config" / "dvsa.yaml").is_file():
            return parent / "config"
    raise ConfigError("cannot find config/dvsa.yaml: set DVSA_CONFIG_DIR to the project's config folder")


def default_parameter_file() -> Path:
    return config_dir() / "dvsa.yaml"


class Lined(dict):
    """A YAML mapping that knows its own line and each key's line (1-based), for error messages."""

    def __init__(self) -> None:
        super().__init__()
        self.line = 0
        self.lines: dict[Any, int] = {}

    def line_of(self, key: Any) -> int:
        """The line of ``key``, else (a key not in the file) the mapping's own."""
        return self.lines.get(key, self.line)


class _LinedLoader(yaml.SafeLoader):
    """Safe loader whose mappings are :class:`Lined`."""


class _Duplicate(yaml.YAMLError):
    """A key given twice in one mapping (plain YAML loading keeps the last one silently)."""

    def __init__(self, key: Any, first: int, again: int) -> None:
        super().__init__(f"key {key!r} on lines {first} and {again}")
        self.key, self.first, self.again = key, first, again


def _lined_mapping(loader: _LinedLoader, node: yaml.MappingNode) -> Lined:
    mapping = Lined()
    mapping.line = node.start_mark.line + 1
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node)
        if key in mapping.lines:
            raise _Duplicate(key, mapping.lines[key], key_node.start_mark.line + 1)
        mapping[key] = loader.construct_object(value_node, deep=True)
        mapping.lines[key] = key_node.start_mark.line + 1
    return mapping


_LinedLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _lined_mapping)


def read_yaml(path: str | os.PathLike[str], *, lined: bool = False, what: str = "") -> Any:
    """``yaml.safe_load`` of ``path``, with errors (ConfigError) that name the file and the line.

    ``lined``: every mapping is a :class:`Lined` (it knows the lines of its keys), for a reader
    whose own errors name the line (scenario and study files); a key given twice in one mapping
    is then an error naming both lines. ``what`` names the file in the "cannot read" error (e.g.
    ``"study file"``).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read {what + ' ' if what else ''}{path}: {exc.strerror}") from None
    try:
        return yaml.load(text, Loader=_LinedLoader if lined else yaml.SafeLoader)  # noqa: S506 - safe loaders
    except _Duplicate as exc:
        raise ConfigError(f"{path} line {exc.again}, key {exc.key!r}: given twice (also on line {exc.first}); "
                          "give each key once") from None
    except yaml.YAMLError as exc:
        mark, context = getattr(exc, "problem_mark", None), getattr(exc, "context_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        # Where the construct the parser was reading starts (an unclosed {...} is reported at the next key).
        started = f" ({exc.context} that starts on line {context.line + 1})" if context and exc.context else ""
        raise ConfigError(f"{path}{where}: invalid YAML: {getattr(exc, 'problem', exc)}{started}") from None


def node_parameters(path: str | os.PathLike[str], node: str, namespace: str = NAMESPACE) -> dict[str, Any]:
    """The parameters a node named ``node`` in ``namespace`` gets from a ROS parameter file."""
    data = read_yaml(path)
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: expected a mapping of node names to 'ros__parameters'")
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    patterns = ["/**", f"/**/{node}", node, f"{ns}/{node}", f"{ns}/{node}".lstrip("/")]
    merged: dict[str, Any] = {}
    for key in patterns:
        section = data.get(key)
        if section is None:
            continue
        if not isinstance(section, Mapping) or not isinstance(section.get("ros__parameters"), Mapping):
            raise ConfigError(f"{path}: section {key!r} must hold a 'ros__parameters' mapping")
        merged.update(section["ros__parameters"])
    return merged
