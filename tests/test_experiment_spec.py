"""Experiment files: validation with unknown keys rejected, path resolution, grid expansion."""

from __future__ import annotations

import textwrap

import pytest

from geovo.errors import ConfigError
from geovo.experiment.grid import expand, format_value, nest, run_name
from geovo.experiment.spec import load_experiment
from geovo.experiment.tasks import validate_params


def write(tmp_path, text: str, name: str = "exp.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text), encoding="utf-8")
    return p


BASIC = """
    name: demo
    task: toy
    datasets:
      - name: seq06
        path: ${GEOVO_DATA}/kitti-odometry/06
      - {name: local, path: data/here, params: {radius_m: 10}}
    axes:
      scale_error: [0.0, 0.01, 0.1]
      seed: [1, 2]
    fixed: {noise_m: 0.5}
"""


def test_grid_is_datasets_times_axes_product_with_parameter_names(tmp_path, monkeypatch):
    monkeypatch.setenv("GEOVO_DATA", "/data/root")
    spec = load_experiment(write(tmp_path, BASIC))
    assert spec.datasets[0].path == "/data/root/kitti-odometry/06"
    # relative paths are relative to the experiment file, not the working directory
    assert spec.datasets[1].path == str((tmp_path / "data" / "here").resolve())
    runs = expand(spec)
    assert len(runs) == 2 * 3 * 2
    assert runs[0].name == "seq06__scale_error=0.0__seed=1"
    assert runs[3].name == "seq06__scale_error=0.01__seed=2"
    assert len({r.name for r in runs}) == len(runs)
    local = [r for r in runs if r.dataset.name == "local"][0]
    assert local.params == {"noise_m": 0.5, "radius_m": 10, "scale_error": 0.0, "seed": 1}
    for r in runs:
        validate_params(r)


@pytest.mark.parametrize(
    "snippet, fragment",
    [
        ("axis: {seed: [1]}", "axis"),  # typo of 'axes'
        ("datasets: [{name: a, path: x, gpss: y}]", "gpss"),
        ("datasets: [{name: a}]", "exactly one of 'path' or 'synthetic'"),
        ("datasets: [{name: a, path: x, synthetic: {}}]", "found both"),
        ("datasets: [{name: 'a b', path: x}]", "dataset name"),
        ("datasets: [{name: a, path: x}, {name: a, path: y}]", "unique"),
        ("axes: {seed: []}", "no values"),
        ("axes: {seed: [1, 1]}", "repeats"),
        ("axes: {seed: [1]}\nfixed: {seed: 2}", "both swept and fixed"),
    ],
)
def test_invalid_files_fail_with_the_field_named(tmp_path, snippet, fragment):
    base = "task: toy\n"
    if not snippet.startswith("datasets"):
        base += "datasets: [{name: a, path: x}]\n"
    p = write(tmp_path, base + snippet + "\n")
    with pytest.raises(ConfigError) as ei:
        load_experiment(p)
    msg = str(ei.value)
    assert str(p) in msg and fragment in msg and "\n" not in msg


def test_unknown_run_parameter_is_rejected_before_running(tmp_path):
    p = write(tmp_path, "task: toy\ndatasets: [{name: a, path: x}]\naxes: {scale_eror: [0.1]}\n")
    run = expand(load_experiment(p))[0]
    with pytest.raises(ConfigError, match="unknown parameter 'scale_eror'"):
        validate_params(run)


def test_unset_variable_and_bad_yaml_are_one_line_errors(tmp_path, monkeypatch):
    monkeypatch.delenv("NOPE_NOT_SET", raising=False)
    p = write(tmp_path, "task: toy\ndatasets: [{name: a, path: '${NOPE_NOT_SET}/x'}]\n")
    with pytest.raises(ConfigError, match=r"datasets\[0\]\.path.*NOPE_NOT_SET"):
        load_experiment(p)
    p = write(tmp_path, "task: toy\ndatasets: [{name: a, path: x}\n", "bad.yaml")
    with pytest.raises(ConfigError, match=r"bad\.yaml:\d+: not valid YAML"):
        load_experiment(p)


def test_names_are_sanitised_and_stay_unique():
    assert format_value(0.01) == "0.01" and format_value(True) == "true"
    assert format_value("/calib/lcd screen.yaml") == "lcd screen"
    assert run_name("d", {"calib": "/x/lcd screen.yaml"}) == "d__calib=lcd-screen"
    assert "/" not in run_name("d", {"p": "a/b"})
    long = run_name("d", {"k" * 200: 1})
    assert len(long) <= 150


def test_colliding_names_get_a_hash(tmp_path):
    p = write(tmp_path, "task: toy\ndatasets: [{name: a, path: x}]\n"
              "axes: {start_log: ['/p/q.log', '/r/q.log']}\n")
    names = [r.name for r in expand(load_experiment(p))]
    assert len(set(names)) == 2 and all(n.startswith("a__start_log=q__") for n in names)


def test_nest_dotted_keys():
    assert nest({"a.b": 1, "a.c": 2, "d": 3}) == {"a": {"b": 1, "c": 2}, "d": 3}


def test_example_experiment_is_valid():
    """examples/floor_x_step.yaml: floor x frame step on the synthetic drive and KITTI 06."""
    from pathlib import Path

    spec = load_experiment(Path(__file__).resolve().parents[1] / "examples" / "floor_x_step.yaml")
    runs = expand(spec)
    assert [d.name for d in spec.datasets] == ["simdrive", "kitti06"]
    assert spec.datasets[1].path.endswith("kitti-odometry/06")
    assert len(runs) == 2 * 2 * 3
    for r in runs:
        cfg = validate_params(r)
        assert cfg.estimator.disparity_floor_px == r.swept["disparity_floor_px"]
        assert cfg.frame_step == r.swept["frame_step"]


def test_toy_example_is_valid():
    from pathlib import Path

    spec = load_experiment(Path(__file__).resolve().parents[1] / "examples" / "toy_grid.yaml")
    runs = expand(spec)
    assert len(runs) == 6
    for r in runs:
        validate_params(r)
