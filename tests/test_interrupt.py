"""Issue 9, class 9: Ctrl-C prints `geovo: interrupted`, exits 130, no traceback, no half folder.

Real SIGINTs go to real subprocesses; the numba path (SIGINT inside compiled code
becomes a SystemError caused by KeyboardInterrupt) is checked both by a subprocess
rendering large frames and in-process with the error numba raises.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from geovo.cli import is_interrupt

# A geovo command that starts writing an output folder through replace_dir and then
# blocks: the interrupt must leave neither the folder nor its temporary sibling.
SLOW_COMMAND = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from geovo import cli
    from geovo.io.atomic import atomic_write_text, replace_dir

    def slow(out: Path) -> None:
        with replace_dir(out) as tmp:
            atomic_write_text(tmp / "poses.txt", "half\\n")
            print("ready", flush=True)
            time.sleep(60)

    cli.app.command("slow")(slow)
    sys.argv = ["geovo", "slow", sys.argv[1]]
    cli.main()
""")

RENDER_LOOP = textwrap.dedent("""
    import sys
    from dataclasses import replace
    import numpy as np
    from geovo.sim.camera import make_camera
    from geovo.sim.config import DriveConfig, MotionConfig, RenderConfig
    from geovo.sim.drive import simulate_drive
    from geovo.sim.render import make_scene, render_view_depth

    cfg = DriveConfig(motion=MotionConfig(**(DriveConfig().motion.model_dump()
                                             | {"duration_s": 2.0})))
    data = simulate_drive(cfg)
    scene = make_scene(data.street, RenderConfig(), np.random.default_rng(0))
    cam = make_camera(cfg.rig)
    big = replace(cam, f_px=cam.f_px * 6, cx_px=cam.cx_px * 6, cy_px=cam.cy_px * 6,
                  width_px=cam.width_px * 6, height_px=cam.height_px * 6)
    render_view_depth(scene, data.poses_world[0], cam)  # compile/load before "ready"
    try:
        # "ready" inside the try: the parent's SIGINT may land while print returns
        print("ready", flush=True)
        while True:
            render_view_depth(scene, data.poses_world[0], big)
    except KeyboardInterrupt:
        print("keyboard-interrupt", flush=True)
""")


def default_sigint() -> None:
    """Child side: SIGINT as a terminal gives it. A job started in the background of a
    non-interactive shell (`make test &`, some CI runners) inherits SIGINT ignored, and
    Python then installs no KeyboardInterrupt handler: Ctrl-C could not be tested."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _interrupt(code: str, *args: str, timeout_s: float = 120) -> subprocess.CompletedProcess:
    p = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env={**os.environ, "CI": ""},
                         preexec_fn=default_sigint)
    try:
        line = p.stdout.readline()
        assert line.strip() == "ready", p.stderr.read()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=timeout_s)
    finally:
        p.kill()  # never leave a child spinning after a failed check (a no-op once it exited)
    return subprocess.CompletedProcess(p.args, p.returncode, out, err)


def test_ctrl_c_exits_130_and_leaves_no_folder(tmp_path: Path):
    out = tmp_path / "run"
    res = _interrupt(SLOW_COMMAND, str(out))
    assert res.returncode == 130
    assert "geovo: interrupted" in res.stderr and "Traceback" not in res.stderr
    assert list(tmp_path.iterdir()) == []  # neither run/ nor .run.*.tmp


def test_ctrl_c_inside_numba_renderer_is_a_keyboard_interrupt():
    res = _interrupt(RENDER_LOOP)
    assert "SystemError" not in res.stderr and "Traceback" not in res.stderr, res.stderr
    assert res.stdout.strip().endswith("keyboard-interrupt")


def test_numba_system_error_becomes_keyboard_interrupt(monkeypatch):
    from geovo.sim import render

    def numba_like(*args, **kwargs):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            raise SystemError("CPUDispatcher returned a result with an exception set") from ki

    monkeypatch.setattr(render, "_call_kernel", numba_like)
    monkeypatch.setattr(render, "_image_boxes", lambda *a: (np.zeros(0, int), None))
    with pytest.raises(KeyboardInterrupt):
        render.render_view_depth(None, np.eye(4), None)


def test_is_interrupt_follows_the_cause_chain():
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            raise SystemError("numba") from ki
    except SystemError as err:
        assert is_interrupt(err)
    assert not is_interrupt(SystemError("a real bug"))


# Ctrl-C while geovo's modules load: the entry point is imported, then the import of the
# command modules blocks (a finder that sleeps on `geovo.cli`), and SIGINT lands inside it.
SLOW_IMPORT = textwrap.dedent("""
    import sys, time
    import importlib.abc

    class Slow(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name == "geovo.cli":
                print("ready", flush=True)
                time.sleep(60)
            return None

    from geovo._entry import main
    sys.meta_path.insert(0, Slow())
    sys.argv = ["geovo", "--help"]
    main()
""")


def test_ctrl_c_while_modules_load_is_one_line():
    res = _interrupt(SLOW_IMPORT)
    assert res.returncode == 130, res.stderr
    assert res.stderr == "geovo: interrupted\n"


def test_console_script_goes_through_the_guarded_entry():
    import tomllib

    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    scripts = tomllib.loads(pyproject.read_text())["project"]["scripts"]
    assert scripts["geovo"] == "geovo._entry:main"
    main_py = Path(__file__).resolve().parents[1] / "src" / "geovo" / "__main__.py"
    assert "geovo._entry" in main_py.read_text()
