"""Grid expansion: datasets x cross product of the axes -> runs with parameter-derived names.

A run's folder name is built from its dataset and swept values only
(`kitti06__disparity_floor_px=0.01__frame_step=2`), so the same experiment
always maps to the same folders and `--resume` can recognise finished work.
Names are sanitised to a portable character set; if two runs would share a
name (values that differ only in stripped characters) a short hash of the
parameters tells them apart.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from geovo.experiment.spec import DatasetSpec, ExperimentSpec, Scalar

_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]+")
MAX_NAME_CHARS = 150


@dataclass(frozen=True)
class Run:
    """One grid point: a dataset and the full parameter set of the task."""

    name: str
    dataset: DatasetSpec
    swept: dict[str, Scalar]  # only the axis values (they make the name)
    params: dict[str, Scalar]  # fixed + dataset params + swept values, flat (dotted keys)
    task: str
    evaluation: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "task": self.task,
            "dataset": self.dataset.model_dump(),
            "swept": self.swept,
            "params": self.params,
            "evaluation": self.evaluation,
        }

    @staticmethod
    def from_json(d: dict[str, Any]) -> Run:
        return Run(
            name=d["name"],
            dataset=DatasetSpec.model_validate(d["dataset"]),
            swept=dict(d["swept"]),
            params=dict(d["params"]),
            task=d["task"],
            evaluation=dict(d["evaluation"]),
        )

    def identity(self) -> str:
        """What must match for a finished folder to count as this run on --resume."""
        d = self.to_json()
        return json.dumps(
            {k: d[k] for k in ("task", "dataset", "params", "evaluation")}, sort_keys=True
        )


def format_value(v: Scalar) -> str:
    """Short, stable text of one axis value: floats via repr, paths by their file stem."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str) and ("/" in v or "\\" in v):
        return Path(v).stem or v
    return str(v)


def sanitise(text: str) -> str:
    return _UNSAFE.sub("-", text).strip("-.") or "run"


def _short_hash(obj: Any) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:8]


def run_name(dataset: str, swept: dict[str, Scalar]) -> str:
    parts = [dataset] + [f"{k}={format_value(v)}" for k, v in swept.items()]
    name = sanitise("__".join(parts))
    if len(name) > MAX_NAME_CHARS:
        name = name[: MAX_NAME_CHARS - 10].rstrip("-_.") + "__" + _short_hash(swept)
    return name


def expand(spec: ExperimentSpec) -> list[Run]:
    """All runs in a deterministic order: datasets in file order, then axes row-major."""
    keys = list(spec.axes)
    combos = list(itertools.product(*(spec.axes[k] for k in keys))) if keys else [()]
    runs: list[Run] = []
    evaluation = spec.evaluation.model_dump()
    for ds in spec.datasets:
        for combo in combos:
            swept = dict(zip(keys, combo, strict=True))
            params = {**spec.fixed, **ds.params, **swept}
            runs.append(
                Run(run_name(ds.name, swept), ds, swept, params, spec.task, evaluation)
            )
    seen: dict[str, int] = {}
    for r in runs:
        seen[r.name] = seen.get(r.name, 0) + 1
    out = []
    for r in runs:
        if seen[r.name] > 1:
            r = Run(r.name + "__" + _short_hash(r.params), r.dataset, r.swept, r.params,
                    r.task, r.evaluation)
        out.append(r)
    return out


def nest(flat: dict[str, Any]) -> dict[str, Any]:
    """{'a.b': 1, 'c': 2} -> {'a': {'b': 1}, 'c': 2}, so axes can reach nested config fields."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ValueError(f"parameter {key!r} conflicts with a scalar at {p!r}")
        node[parts[-1]] = value
    return out
