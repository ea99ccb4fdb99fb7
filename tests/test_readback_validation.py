"""Issue 21, class 4: files geovo wrote and reads back are validated like user input.

`georef --from DIR` reads an evaluate folder's config.json and metrics.json; a file
edited by hand (or broken by another tool) gives one line naming the file and the field,
never a ValueError or a pydantic dump.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from geovo.errors import DataError
from geovo.report.georef_output import read_evaluate_folder


def folder(tmp_path: Path, metrics: dict, evaluate: dict | None = None,
           inputs: object = None) -> Path:
    d = tmp_path / "ev"
    d.mkdir(exist_ok=True)
    (d / "metrics.json").write_text(json.dumps(metrics))
    (d / "config.json").write_text(json.dumps(
        {"inputs": {"poses": "/p", "gps": "/g"} if inputs is None else inputs,
         "evaluate": evaluate or {}}))
    return d


@pytest.mark.parametrize(("metrics", "evaluate", "inputs", "words"), [
    ({"offset_s": "3.0"}, None, None, r"metrics.json: 'offset_s': expected a finite number, "
     r"found \"3.0\""),
    ({"offset_s": True}, None, None, r"'offset_s': expected a finite number, found true"),
    ({}, None, None, r"'offset_s': expected a finite number, found null"),
    ({"offset_s": 1.0, "clock_rate": "fast"}, None, None, r"'clock_rate': expected a finite"),
    ({"offset_s": 1.0, "clock_rate": 0.5}, None, None, r"'clock_rate' 0.5: expected a rate "
     r"error below 0.01"),
    ({"offset_s": 1.0, "clock_t0_s": [1]}, None, None, r"'clock_t0_s': expected a finite"),
    ({"offset_s": 1.0, "align_window": [5, 2]}, None, None, r"'align_window' \[5, 2\]: "
     r"expected \[first, last\]"),
    ({"offset_s": 1.0, "align_window": "0-3"}, None, None, r"'align_window' \"0-3\""),
    ({"offset_s": 1.0}, {"frame_step": "three"}, None, r"config.json: 'evaluate.frame_step'"),
    ({"offset_s": 1.0}, {"align": {"method": "magic"}}, None,
     r"config.json: 'evaluate.align.method'"),
    ({"offset_s": 1.0}, None, ["a", "b"], r"config.json: 'inputs': expected an object of file "
     r"paths"),
    ({"offset_s": 1.0}, None, {"poses": 3}, r"'inputs': expected an object of file paths"),
])
def test_a_broken_evaluate_folder_is_one_line(tmp_path, metrics, evaluate, inputs, words):
    d = folder(tmp_path, metrics, evaluate, inputs)
    with pytest.raises(DataError, match=words) as err:
        read_evaluate_folder(d)
    assert "\n" not in str(err.value)


def test_a_sound_folder_reads(tmp_path):
    d = folder(tmp_path, {"offset_s": 3.054, "clock_rate": 1e-5, "align_window": [0, 3]})
    inputs, cfg, metrics = read_evaluate_folder(d)
    assert inputs["poses"] == "/p" and metrics["offset_s"] == 3.054


def test_georef_from_a_broken_folder_through_the_cli(tmp_path, monkeypatch, capsys):
    from geovo import cli

    d = folder(tmp_path, {"offset_s": float("nan")})
    (d / "metrics.json").write_text('{"offset_s": NaN}')  # Python's json writes this
    monkeypatch.setattr("sys.argv", ["geovo", "georef", "--from", str(d), "--out",
                                     str(tmp_path / "g")])
    with pytest.raises(SystemExit) as ex:
        cli.main()
    err = capsys.readouterr().err
    assert ex.value.code == 1 and err.count("\n") == 1
    assert "metrics.json: 'offset_s': expected a finite number, found NaN" in err
