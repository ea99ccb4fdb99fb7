"""Issue 21: random sequences of commands into a few shared folders, with random Ctrl-Cs.

After every step each folder is either untouched by that step (same checksums) or the
complete output of the step's command: its manifest names that command and lists
exactly the files there. No temporary sibling is ever left behind. The commands run
in-process through the CLI entry (as the console script does); an interrupt is a
KeyboardInterrupt raised at the k-th atomic file write of the step, the place where
a real Ctrl-C does the most harm.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from geovo import cli
from geovo.io import atomic
from test_datasets_kitti_odometry import make_kitti

FOLDERS = ("a", "b", "c")
COMMANDS = ("run", "evaluate", "georef", "simulate", "degrade", "experiment")
OWNER = {"run": "geovo run", "evaluate": "geovo evaluate", "georef": "geovo georef",
         "simulate": "geovo simulate drive"}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("inputs")
    kitti = make_kitti(root / "kitti")
    drive = root / "drive"
    _cli("simulate", "drive", "--no-render", "--duration-s", "40", "--out", drive)
    ev = root / "ev"
    _cli("evaluate", "--poses", drive / "vo_sim.txt", "--gps", drive / "gps.gpx",
         "--frame-times", drive / "frame_times.txt", "--frame-step", "3", "--out", ev)
    grid = root / "toy.yaml"
    grid.write_text("name: toy\ntask: toy\ndatasets:\n  - {name: loop, path: .}\n"
                    "axes:\n  scale_error: [0.0, 0.02]\nfixed:\n  n_poses: 20\n")
    return {"kitti": kitti, "drive": drive, "ev": ev, "grid": grid}


def _cli(*args) -> int:
    import sys

    old = sys.argv
    sys.argv = ["geovo", *map(str, args)]
    try:
        cli.main()
    except SystemExit as ex:
        return int(ex.code or 0)
    finally:
        sys.argv = old
    return 0


def _args(cmd: str, out: Path, inp: dict[str, Path]) -> list:
    d = inp["drive"]
    return {
        "run": ["run", inp["kitti"], "--out", out],
        "evaluate": ["evaluate", "--poses", d / "vo_sim.txt", "--gps", d / "gps.gpx",
                     "--frame-times", d / "frame_times.txt", "--frame-step", "3",
                     "--out", out],
        "georef": ["georef", "--from", inp["ev"], "--out", out],
        "simulate": ["simulate", "drive", "--no-render", "--duration-s", "8", "--out", out],
        "degrade": ["gps", "degrade", d / "gps.gpx", "--out", out / "consumer.gpx"],
        "experiment": ["experiment", inp["grid"], "--workers", "1", "--out", out],
    }[cmd]


def _sums(folder: Path) -> dict[str, str] | None:
    if not folder.exists():
        return None
    return {str(f.relative_to(folder)): hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted(folder.rglob("*")) if f.is_file()}


def _complete_output_of(folder: Path, command: str) -> bool:
    m = json.loads((folder / atomic.MANIFEST).read_text()) if (
        folder / atomic.MANIFEST).is_file() else None
    if m is None or m.get("command") != command:
        return False
    present = {str(f.relative_to(folder)) for f in folder.rglob("*") if f.is_file()}
    return present == set(m["files"]) | {atomic.MANIFEST}


step = st.tuples(st.sampled_from(COMMANDS), st.sampled_from(FOLDERS),
                 st.one_of(st.none(), st.integers(0, 12)))


@settings(max_examples=2, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(steps=st.lists(step, min_size=4, max_size=5))
def test_every_folder_is_one_commands_whole_output_or_untouched(steps, inputs, monkeypatch):
    real_open = atomic.atomic_open
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for cmd, name, interrupt_at in steps:
            folder = root / name
            before = {n: _sums(root / n) for n in FOLDERS}
            writes = [0]

            def maybe_interrupt(*a, _k=interrupt_at, _w=writes, **k):
                _w[0] += 1
                if _k is not None and _w[0] > _k:
                    raise KeyboardInterrupt
                return real_open(*a, **k)

            monkeypatch.setattr(atomic, "atomic_open", maybe_interrupt)
            code = _cli(*_args(cmd, folder, inputs))
            monkeypatch.setattr(atomic, "atomic_open", real_open)
            assert code in (0, 1, 130), (cmd, name, code)
            leftovers = [p.name for p in root.iterdir() if p.name.startswith(".")]
            assert leftovers == [], (cmd, name, leftovers)
            for n in FOLDERS:
                after = _sums(root / n)
                if after == before[n]:
                    continue
                # changed: only the step's folder, and only by a success of its command
                assert n == name and code == 0, (cmd, name, n, code)
                if cmd in OWNER:
                    assert _complete_output_of(root / n, OWNER[cmd]), (cmd, n)
                elif cmd == "degrade":  # a file pair into a plain folder, nothing else
                    added = set(after) - set(before[n] or {})
                    assert added <= {"consumer.gpx", "consumer.truth.json", "truth.json"}
                    assert all(before[n][f] == after[f] for f in before[n] or {}
                               if f not in ("consumer.gpx",))
                else:  # experiment: its own files only, never another command's manifest
                    assert atomic.MANIFEST not in after
