"""The built-in task kinds, imported on first use (the VO kind pulls in OpenCV and numba)."""

from __future__ import annotations

import importlib

from geovo.errors import ConfigError
from geovo.experiment import registry
from geovo.experiment.registry import TaskKind

BUILTIN = {"toy": "geovo.experiment.toy_task", "vo": "geovo.experiment.vo_task"}


def get_kind(name: str) -> TaskKind:
    """The registered kind `name`, importing its built-in module when needed."""
    if registry.registered(name) is None and name in BUILTIN:
        importlib.import_module(BUILTIN[name])  # registers itself
    kind = registry.registered(name)
    if kind is None:
        known = sorted(set(registry.names()) | set(BUILTIN))
        raise ConfigError(f"task: unknown task kind {name!r}, expected one of {known}")
    return kind
