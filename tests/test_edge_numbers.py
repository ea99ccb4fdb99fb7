"""Issue 9, class 8: numbers are validated at the edge; `report` skips wrong-shape runs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from geovo.calib.calibrate import check_alpha, parse_board
from geovo.errors import ConfigError
from geovo.report.experiment_report import ReportWarning, collect


@pytest.mark.parametrize("text", ["99999999999x6", "9x1", "201x6", "x6", "9 by 6"])
def test_board_refused(text: str):
    with pytest.raises(ConfigError, match="--board"):
        parse_board(text)


def test_board_limits_accepted():
    assert parse_board("2x200") == (2, 200)


@pytest.mark.parametrize("alpha", [5.0, -0.5, 1.0001, math.nan, math.inf])
def test_alpha_refused(alpha: float):
    with pytest.raises(ConfigError, match="--alpha"):
        check_alpha(alpha)


@pytest.mark.parametrize("alpha", [0.0, 0.5, 1.0, -1.0])
def test_alpha_accepted(alpha: float):
    check_alpha(alpha)


@pytest.mark.parametrize("square", ["nan", "inf", "-1", "0"])
def test_calibrate_square_refused_before_search(tmp_path: Path, square: str, monkeypatch, capsys):
    from geovo import cli

    monkeypatch.setattr("geovo.commands.calibrate.calibrate_stereo",
                        lambda *a, **k: pytest.fail("board search ran"))
    monkeypatch.setattr("sys.argv", ["geovo", "calibrate", str(tmp_path), "--square", square,
                                     "--out", str(tmp_path / "c.yaml")])
    with pytest.raises(SystemExit) as ex:
        cli.main()
    err = capsys.readouterr().err
    assert ex.value.code == 1 and err.count("\n") == 1 and "--square" in err


def _run_dir(root: Path, name: str, result) -> None:
    d = root / name
    d.mkdir(parents=True)
    (d / "run.json").write_text(json.dumps({"name": name, "dataset": {"name": "ds"}}))
    (d / "result.json").write_text(json.dumps(result))


@pytest.mark.parametrize("bad", [[], {"name": 3, "dataset": "ds"}, {"name": "b"},
                                 {"name": "b", "dataset": "ds", "metrics": [1, 2]}, "text"])
def test_report_skips_wrong_shape_result(tmp_path: Path, bad):
    _run_dir(tmp_path, "a", {"name": "a", "dataset": "ds", "metrics": {"x": 1.0}})
    _run_dir(tmp_path, "b", bad)
    with pytest.warns(ReportWarning, match=r"skipped run b: .*result\.json"):
        records = collect(tmp_path)
    assert [r.name for r in records] == ["a"]


def test_report_command_warns_in_one_line(tmp_path: Path, monkeypatch, capsys):
    from geovo import cli

    _run_dir(tmp_path, "a", {"name": "a", "dataset": "ds", "metrics": {"x": 1.0}})
    _run_dir(tmp_path, "b", [1, 2])
    monkeypatch.setattr("sys.argv", ["geovo", "report", str(tmp_path), "--no-map"])
    cli.main()
    err = capsys.readouterr().err
    warn = [ln for ln in err.splitlines() if "warning" in ln]
    assert len(warn) == 1 and "skipped run b" in warn[0] and "Traceback" not in err
    assert (tmp_path / "report.html").exists()
