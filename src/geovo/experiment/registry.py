"""The task registry: task kinds by name. It imports no module that registers in it.

A task kind is a function `(run, run_dir) -> dict` plus a pydantic model of its
parameters (so the whole grid is validated before anything starts) and an
optional `prepare` step that materialises a dataset once per experiment (the
synthetic drive). Modules defining a kind call `register` when imported;
`geovo.experiment.kinds` imports the built-in ones on first use.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from geovo.experiment.grid import Run, nest
from geovo.experiment.spec import DatasetSpec

ProgressCb = Callable[[int, int], None]


@dataclass(frozen=True)
class TaskKind:
    name: str
    params_model: type[BaseModel]
    run: Callable[[Run, Path], dict[str, Any]]
    # (dataset, target folder or URL, task map (serial or the cluster), progress(done, total))
    # -> the dataset with its files filled in; see geovo.experiment.datasets
    prepare: Callable[[DatasetSpec, str, Any, ProgressCb | None], DatasetSpec] | None = None
    # Maps the user's flat parameter names (short aliases allowed) to dotted model paths.
    normalise: Callable[[dict[str, Any]], dict[str, Any]] | None = None

    def params(self, flat: dict[str, Any]) -> BaseModel:
        """The validated parameter model of one run."""
        if self.normalise is not None:
            flat = self.normalise(flat)
        return self.params_model.model_validate(nest(flat))


_KINDS: dict[str, TaskKind] = {}


def register(kind: TaskKind) -> TaskKind:
    _KINDS[kind.name] = kind
    return kind


def registered(name: str) -> TaskKind | None:
    return _KINDS.get(name)


def names() -> list[str]:
    return sorted(_KINDS)
