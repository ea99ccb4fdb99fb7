"""The experiment file: which datasets, which parameter axes to sweep, which evaluation to run.

A YAML file is validated by pydantic with unknown keys rejected, so a typo in
an axis or a field name fails before any run starts. Paths may use
`${GEOVO_DATA}` (or any environment variable) and are resolved relative to the
experiment file. The run parameters themselves are checked later against the
chosen task kind's own parameter model (see `geovo.experiment.tasks`).
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from geovo.errors import ConfigError
from geovo.io.text import read_text

Scalar = bool | int | float | str

_VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class DatasetSpec(_Strict):
    """One recording (a folder) or one synthetic drive, with optional references."""

    name: str = Field(description="Short name used in run folder names ([A-Za-z0-9._-]).")
    path: str | None = Field(None, description="Dataset folder (KITTI odometry, EuRoC, ...).")
    synthetic: dict[str, Any] | None = Field(
        None, description="Simulator configuration; the drive is generated once per experiment."
    )
    gps: str | None = Field(None, description="GPS log (GPX/NMEA/CSV) for the GPS evaluation.")
    frame_times: str | None = Field(None, description="Camera timestamps file [s], one a line.")
    ground_truth: str | None = Field(None, description="Ground-truth poses (KITTI or TUM).")
    params: dict[str, Scalar] = Field(
        default_factory=dict, description="Run parameters fixed for this dataset only."
    )

    @field_validator("name")
    @classmethod
    def _check_name(cls, v: str) -> str:
        if not _NAME.match(v):
            raise ValueError(f"dataset name must match [A-Za-z0-9._-]+, got {v!r}")
        return v

    @model_validator(mode="after")
    def _has_source(self) -> DatasetSpec:
        # Both are set only after `prepare` generated the synthetic drive into `path`.
        if self.path is None and self.synthetic is None:
            raise ValueError(f"dataset {self.name!r}: give exactly one of 'path' or 'synthetic'")
        return self


class EvaluationSpec(_Strict):
    """Which scores each run computes (METHOD §3-5)."""

    gps: bool = Field(True, description="GPS sync + alignment + Δs/Δφ metrics when a log exists.")
    ground_truth: bool = Field(True, description="APE/RPE/KITTI segments when poses exist.")
    config: dict[str, Any] = Field(
        default_factory=dict, description="Overrides of geovo.config.EvaluateConfig."
    )


class ExperimentSpec(_Strict):
    """A whole experiment: the cross product of datasets and axes, each run one task call."""

    name: str = "experiment"
    task: str = Field("vo", description="Task kind of every run (geovo.experiment.tasks).")
    datasets: list[DatasetSpec] = Field(min_length=1)
    axes: dict[str, list[Scalar]] = Field(
        default_factory=dict,
        description="Parameter name -> values; the grid is their cross product (in file order).",
    )
    fixed: dict[str, Scalar] = Field(
        default_factory=dict, description="Parameters set identically for every run."
    )
    evaluation: EvaluationSpec = EvaluationSpec()
    retries: int = Field(0, ge=0, description="Extra attempts when a worker process dies.")
    # Where the file came from, so relative paths can be reported and resolved.
    source: str | None = None

    @field_validator("axes")
    @classmethod
    def _check_axes(cls, v: dict[str, list[Scalar]]) -> dict[str, list[Scalar]]:
        for key, values in v.items():
            if not values:
                raise ValueError(f"axis {key!r} has no values")
            if len({repr(x) for x in values}) != len(values):
                raise ValueError(f"axis {key!r} repeats a value: {values}")
        return v

    @model_validator(mode="after")
    def _check(self) -> ExperimentSpec:
        names = [d.name for d in self.datasets]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"dataset names must be unique, repeated: {dup}")
        both = sorted(set(self.axes) & set(self.fixed))
        if both:
            raise ValueError(f"parameters both swept and fixed: {both}")
        return self


def expand_vars(text: str, where: str) -> str:
    """Replace ${VAR} by the environment value; GEOVO_DATA falls back to the shared data root."""

    def sub(m: re.Match) -> str:
        var = m.group(1)
        if var in os.environ:
            return os.environ[var]
        if var == "GEOVO_DATA":
            return str(default_data_root())
        raise ConfigError(f"{where}: environment variable ${{{var}}} is not set")

    return _VAR.sub(sub, text)


def default_data_root() -> Path:
    """$GEOVO_DATA, else ../shared/data beside the source checkout."""
    env = os.environ.get("GEOVO_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[3].parent / "shared" / "data"


def _resolve(value: str | None, base: Path, where: str) -> str | None:
    if value is None:
        return None
    p = Path(expand_vars(value, where)).expanduser()
    return str((base / p).resolve() if not p.is_absolute() else p)


def resolve_paths(spec: ExperimentSpec, base: Path) -> ExperimentSpec:
    """A copy with every dataset path absolute (variables expanded, relative to `base`)."""
    where = spec.source or "experiment"
    datasets = []
    for i, d in enumerate(spec.datasets):
        upd = {
            k: _resolve(getattr(d, k), base, f"{where}: datasets[{i}].{k}")
            for k in ("path", "gps", "frame_times", "ground_truth")
        }
        datasets.append(d.model_copy(update=upd))
    return spec.model_copy(update={"datasets": datasets})


def load_experiment(path: str | os.PathLike) -> ExperimentSpec:
    """Read, validate and resolve an experiment YAML file; errors name the file and field."""
    p = Path(path)
    text = read_text(p, "experiment YAML")
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        problem = " ".join(str(getattr(err, "problem", None) or err).split())
        raise ConfigError(f"{p}{line}: not valid YAML ({problem})") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{p}: expected a mapping at the top level, found {type(raw).__name__}")
    if "source" in raw:
        raise ConfigError(f"{p}: 'source' is set by geovo, remove it from the file")
    for i, d in enumerate(raw.get("datasets") or []):
        if isinstance(d, dict) and "path" in d and "synthetic" in d:
            raise ConfigError(
                f"{p}: datasets[{i}]: give exactly one of 'path' or 'synthetic', found both"
            )
    try:
        spec = ExperimentSpec.model_validate({**raw, "source": str(p)})
    except ValidationError as err:
        e = err.errors()[0]
        loc = ".".join(str(x) for x in e["loc"]) or "experiment"
        more = f" (+{len(err.errors()) - 1} more)" if len(err.errors()) > 1 else ""
        raise ConfigError(f"{p}: {loc}: {e['msg']}{more}") from None
    return resolve_paths(spec, p.resolve().parent)

