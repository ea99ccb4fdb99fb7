"""Parallel rendering: the same bytes on any number of threads and for any split into chunks."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys

import numba
import numpy as np
import pytest

from geovo.errors import ConfigError
from geovo.sim.config import DriveConfig, MotionConfig
from geovo.sim.drive import generate_drive, render_frames, scene_of, simulate_drive
from geovo.sim.render import max_threads, render_stereo, render_threads, render_view_depth

SHORT = {"duration_s": 0.4}  # 11 frames at 25 Hz


def _cfg() -> DriveConfig:
    return DriveConfig(motion=MotionConfig(**(DriveConfig().motion.model_dump() | SHORT)))


@pytest.fixture(scope="module")
def drive():
    data = simulate_drive(_cfg())
    return data, scene_of(data)


def _digest(scene, data, frames) -> str:
    """Noise-free image and depth, and the noisy 8-bit pair, of `frames`."""
    h = hashlib.sha256()
    for i in frames:
        img, depth = render_view_depth(scene, data.poses_world[i], data.camera)
        h.update(img.tobytes())
        h.update(depth.tobytes())
        for img8 in render_stereo(scene, data.poses_world[i], data.camera, 2.0, 100 + i):
            h.update(img8.tobytes())
    return h.hexdigest()


def test_image_and_depth_identical_on_1_and_all_threads(drive):
    data, scene = drive
    frames = range(0, len(data.poses_world), 3)
    with render_threads(1) as n1:
        one = _digest(scene, data, frames)
    with render_threads(None) as n_all:
        many = _digest(scene, data, frames)
    assert n1 == 1 and n_all == max_threads()
    assert one == many


def test_identical_with_more_threads_than_cores(drive):
    """A process with 5 numba threads (more than this machine's cores) renders the same."""
    data, scene = drive
    with render_threads(1):
        want = _digest(scene, data, [0, 7])
    code = (
        "import numba; from tests.test_sim_render_parallel import _cfg, _digest;"
        "from geovo.sim.drive import simulate_drive, scene_of;"
        "d = simulate_drive(_cfg()); s = scene_of(d); assert numba.get_num_threads() == 5;"
        "print(_digest(s, d, [0, 7]))"
    )
    env = dict(os.environ, NUMBA_NUM_THREADS="5")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       cwd=root, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == want


def test_render_threads_restores_and_rejects_zero():
    before = numba.get_num_threads()
    with render_threads(1):
        assert numba.get_num_threads() == 1
    assert numba.get_num_threads() == before
    with pytest.raises(ConfigError, match="at least 1"), render_threads(0):
        pass


def test_drive_files_same_for_workers_and_chunks(tmp_path, drive):
    """generate_drive on 1 vs all threads, and frames rendered as two chunks: equal PNG bytes."""
    a = generate_drive(tmp_path / "a", _cfg(), workers=1)
    b = generate_drive(tmp_path / "b", _cfg(), workers=max_threads())
    data, scene = drive
    n = a.n_frames
    render_frames(tmp_path / "c", data, scene, range(6, n))  # chunks in any order
    render_frames(tmp_path / "c", data, scene, range(0, 6))
    for side in ("left", "right"):
        names = sorted(p.name for p in (tmp_path / "a" / side).iterdir())
        assert len(names) == n
        for name in names:
            ref = (tmp_path / "a" / side / name).read_bytes()
            assert (tmp_path / "b" / side / name).read_bytes() == ref, name
            assert (tmp_path / "c" / side / name).read_bytes() == ref, name
    assert np.array_equal(np.loadtxt(a.files["poses_true"]), np.loadtxt(b.files["poses_true"]))


def test_ctrl_c_while_rendering_is_deferred_to_a_clean_keyboard_interrupt():
    """SIGINT inside the block is noted (numba would turn it into SystemError), raised after."""
    import signal

    from geovo.sim.render import interruptible

    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt), interruptible() as check:
        check()  # nothing yet
        os.kill(os.getpid(), signal.SIGINT)
        check()
    assert signal.getsignal(signal.SIGINT) is before


def test_ctrl_c_during_simulate_drive_render(tmp_path):
    """`geovo simulate drive` interrupted while the frame threads write PNGs: exit 130, one
    line, no traceback, neither the output folder nor its temporary sibling left behind."""
    import signal
    import time

    out = tmp_path / "drive"
    p = subprocess.Popen(
        [sys.executable, "-c", "from geovo.cli import main; main()", "simulate", "drive",
         "--out", str(out),
         "--duration-s", "6"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "CI": ""},
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # see test_interrupt
    )
    try:
        deadline = time.monotonic() + 240
        while not list(tmp_path.glob(".drive.*.tmp/left/*.png")):  # rendering has started
            assert p.poll() is None and time.monotonic() < deadline, p.stderr.read()
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 130, err
    assert "geovo: interrupted" in err and "Traceback" not in err, err
    assert list(tmp_path.iterdir()) == []


def test_png_files_are_lossless(tmp_path):
    """The fast PNG settings (Huffman only, Paeth filter) still decode to the same pixels."""
    import cv2

    from geovo.sim.drive import _png

    img = np.random.default_rng(1).integers(0, 256, (48, 64), dtype=np.uint8)
    img[:10] = 128  # flat part too
    _png(img, tmp_path / "a.png")
    assert np.array_equal(cv2.imread(str(tmp_path / "a.png"), cv2.IMREAD_UNCHANGED), img)


def test_scene_textures_same_on_1_and_all_threads(drive):
    """The textures' random numbers are drawn in a fixed order before the parallel part."""
    data, scene = drive  # built on all threads
    with render_threads(1):
        one = scene_of(data)
    for name in ("road", "facade"):
        assert np.array_equal(getattr(one, name).data, getattr(scene, name).data)
        assert np.array_equal(getattr(one, name).meta, getattr(scene, name).meta)
    assert np.array_equal(one.sky.data, scene.sky.data) and np.array_equal(one.q_gain, scene.q_gain)
