"""ROS bags written here with rosbags' writers from real frames and fixes, read back by geovo.

- KITTI 06 frames as ROS 1 (.bag) and ROS 2 (sqlite3, mcap) bags, every image
  encoding: `geovo run` gives the same poses as on the KITTI folder (1e-9).
- camera_info with distortion: geovo rectifies from K, D, R, P.
- fer-bumble's GPX fixes as NavSatFix: `evaluate` gives the same metrics as the GPX.
- bare .mcap / .db3 storage files (no metadata.yaml), also under an odd extension:
  the same frames, topics, poses and GPS metrics as the folder form; damaged files
  are one line naming the file.
"""

from __future__ import annotations

import json
import shutil
from datetime import UTC

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from geovo.config import AlignConfig, EvaluateConfig
from geovo.evaluation import evaluate, load_inputs
from geovo.io.bag_write import BagWriter, write_stereo_bag
from geovo.io.datasets import open_sequence
from geovo.io.datasets.kitti_odometry import KittiOdometrySequence
from geovo.io.datasets.rosbag import RosbagSequence, UnpairedBagFramesWarning
from geovo.io.gps import read_gpx
from geovo.io.gps.nmea import nmea_checksum, read_nmea
from geovo.vo.config import VOConfig
from geovo.vo.pipeline import run_to_dir
from test_evaluate_cli import assert_one_line_error, run_geovo

N = 6
T0_NS = 1_317_600_000 * 10**9
FORMS = {"ros1": ("mono8", "mono16"), "sqlite3": ("rgb8", "bgr8"), "mcap": ("png", "png")}


def _calib(src: KittiOdometrySequence) -> tuple[np.ndarray, np.ndarray]:
    c = np.loadtxt(src.root / "calib.txt", usecols=range(1, 13))
    return c[0].reshape(3, 4), c[1].reshape(3, 4)


def _stamp(src, i: int) -> int:
    return T0_NS + int(round(src.timestamps_s[i] * 1e9))


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    from conftest import require_data

    src = KittiOdometrySequence(require_data("kitti-odometry", "06"))
    p0, p1 = _calib(src)
    root = tmp_path_factory.mktemp("bags")
    out = {}
    for form, enc in FORMS.items():
        path = root / (f"k06_{form}.bag" if form == "ros1" else f"k06_{form}")
        frames = ((_stamp(src, i), *src.load_pair(i)) for i in range(N))
        write_stereo_bag(path, form, frames, p0, p1, enc)
        out[form] = path
    return src, out


@pytest.mark.parametrize("form", list(FORMS))
def test_bag_frames_equal_folder(bags, form):
    src, paths = bags
    seq = open_sequence(paths[form])
    assert isinstance(seq, RosbagSequence) and len(seq) == N
    assert seq.topics == ("/stereo/left/image_raw", "/stereo/right/image_raw")
    assert seq.camera == src.camera.__class__(**{**src.camera.to_dict()})
    # stamps written to the ns: relative times agree with times.txt to 1e-9 s
    np.testing.assert_allclose(seq.timestamps_s, src.timestamps_s[:N] - src.timestamps_s[0],
                               rtol=0, atol=1e-9)
    assert seq.t0_utc.tzinfo is UTC
    # every encoding is lossless for 8-bit grey (mono16 = v << 8, rgb = v,v,v, png)
    for i in (0, 3, 1):  # going back restarts the stream
        left, right = seq.load_pair(i)
        want_l, want_r = src.load_pair(i)
        np.testing.assert_array_equal(left, want_l)
        np.testing.assert_array_equal(right, want_r)


def test_run_on_bag_gives_folder_poses(bags, tmp_path):
    src, paths = bags
    r = run_geovo("run", src.root, "--max-frames", N, "--out", tmp_path / "folder")
    assert r.returncode == 0, r.stderr
    r = run_geovo("run", paths["ros1"], "--max-frames", N, "--out", tmp_path / "ros1")
    assert r.returncode == 0, r.stderr
    ref = np.loadtxt(tmp_path / "folder" / "poses_kitti.txt")
    np.testing.assert_allclose(np.loadtxt(tmp_path / "ros1" / "poses_kitti.txt"), ref,
                               rtol=0, atol=1e-9)
    run_to_dir(paths["mcap"], tmp_path / "mcap", None, sequence_options={
        "left_topic": "/stereo/left/image_raw", "right_topic": "/stereo/right/image_raw"})
    np.testing.assert_allclose(np.loadtxt(tmp_path / "mcap" / "poses_kitti.txt"), ref,
                               rtol=0, atol=1e-9)
    assert np.abs(ref[-1, [3, 7, 11]]).max() > 1.0  # the car moved: the check means something


def test_bag_info_lists_topics(bags):
    src, paths = bags
    r = run_geovo("bag", "info", paths["sqlite3"])
    assert r.returncode == 0, r.stderr
    rate = (N - 1) / (src.timestamps_s[N - 1] - src.timestamps_s[0])
    line = next(ln for ln in r.stdout.splitlines() if "/stereo/left/image_raw" in ln)
    assert f" {N} " in line and f"{rate:.2f}" in line and "stereo image" in line
    assert "calibration" in r.stdout and "finds the stereo pair itself" in r.stdout


def test_bag_rectified_from_camera_info_and_unpaired(kitti06, tmp_path):
    src = KittiOdometrySequence(kitti06)
    p0, p1 = _calib(src)
    w, h = src.camera.width_px, src.camera.height_px
    k = np.array([[700.0, 0, 615.0], [0, 702.0, 180.0], [0, 0, 1]])
    d = np.array([-0.25, 0.08, 1e-3, -5e-4, 0.0])
    rots = [Rotation.from_rotvec(v).as_matrix() for v in ([0.01, -0.006, 0.004],
                                                          [-0.005, 0.01, -0.003])]
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    pts = np.stack([u.ravel(), v.ravel()], 1).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-9)
    maps = []
    for r_, p in zip(rots, (p0, p1), strict=True):
        q = cv2.undistortPoints(pts, k, d, None, r_, p[:3, :3], crit)[:, 0]
        maps.append((q[:, 0].reshape(h, w).astype(np.float32),
                     q[:, 1].reshape(h, w).astype(np.float32)))
    bag = tmp_path / "distorted.bag"
    with BagWriter(bag, "ros1") as wr:
        for side, r_, p in (("left", rots[0], p0), ("right", rots[1], p1)):
            wr.add_camera_info(f"/cam/{side}/camera_info", T0_NS, w, h, k, d, r_, p)
        for i in range(3):
            for s, (side, m) in enumerate(zip(("left", "right"), maps, strict=True)):
                if side == "right" and i == 1:
                    continue  # the right camera dropped a frame
                raw = cv2.remap(src.load_pair(i)[s], m[0], m[1], cv2.INTER_CUBIC)
                wr.add_image(f"/cam/{side}/image_raw", _stamp(src, i) + 3_000_000 * s, raw)
    with pytest.warns(UnpairedBagFramesWarning, match=r"/cam/left/image_raw frame\(s\) 1 "):
        seq = open_sequence(bag)
    assert len(seq) == 2 and seq._maps is not None
    left, right = seq.load_pair(1)  # frame 2 of the source
    for got, want in ((left, src.load_pair(2)[0]), (right, src.load_pair(2)[1])):
        p = cv2.goodFeaturesToTrack(want, 800, 0.01, 8, mask=(want > 0).astype(np.uint8))
        q, st, _ = cv2.calcOpticalFlowPyrLK(want, got, p, None, winSize=(15, 15), maxLevel=2)
        shift = np.linalg.norm((q - p)[st[:, 0] == 1, 0], axis=1)
        # same bound as the KITTI extract test: 1/32 px maps + two interpolations
        assert np.median(shift) < 0.1


def _gga_rmc(fix_t, lat, lon, ele) -> list[str]:
    def dm(x, deg_digits, pos, neg):
        a = abs(x)
        d = int(a)
        return f"{d:0{deg_digits}d}{(a - d) * 60:08.5f}", pos if x >= 0 else neg
    hhmmss = fix_t.strftime("%H%M%S.00")
    la, ns = dm(lat, 2, "N", "S")
    lo, ew = dm(lon, 3, "E", "W")
    out = []
    for body in (f"GPRMC,{hhmmss},A,{la},{ns},{lo},{ew},0.0,0.0,{fix_t.strftime('%d%m%y')},,",
                 f"GPGGA,{hhmmss},{la},{ns},{lo},{ew},1,08,1.0,{ele:.1f},M,,M,,"):
        out.append(f"${body}*{nmea_checksum(body):02X}")
    return out


def test_navsatfix_and_sentence_bags_evaluate_like_files(fer_bumble, tmp_path):
    gpx = read_gpx(fer_bumble / "gps_track.gpx")
    t0_ns = int(gpx.t0_utc.timestamp()) * 10**9 + gpx.t0_utc.microsecond * 1000
    bag = tmp_path / "gps"
    sentences: list[str] = []
    from datetime import timedelta

    with BagWriter(bag, "sqlite3") as wr:
        for i in range(len(gpx)):
            t_ns = t0_ns + int(round(gpx.t_s[i] * 1e9))
            wr.add_navsatfix("/fix", t_ns, gpx.lat_deg[i], gpx.lon_deg[i], gpx.height_m[i],
                             sigma_m=2.5)
            if i == 5:  # a no-fix message in between: skipped
                wr.add_navsatfix("/fix", t_ns + 500_000_000, 0.0, 0.0, 0.0, status=-1)
            if i < 40:
                for s in _gga_rmc(gpx.t0_utc + timedelta(seconds=float(gpx.t_s[i])),
                                  gpx.lat_deg[i], gpx.lon_deg[i], gpx.height_m[i]):
                    wr.add_sentence("/nmea_sentence", t_ns, s)
                    sentences.append(s)
    # first-n: the default auto alignment weights fixes by their quality, which the GPX
    # gives as HDOP and NavSatFix as a covariance, so it may differ by design
    cfg = EvaluateConfig(frame_step=3, align=AlignConfig(method="first-n"))
    vo, times = fer_bumble / "vo" / "libviso2_lcd_corrected.txt", fer_bumble / "frame_times.txt"
    traj, g_file, _ = load_inputs(vo, fer_bumble / "gps_track.gpx", times, cfg)
    _, g_bag, _ = load_inputs(vo, bag, times, cfg, gps_topic="/fix")
    assert len(g_bag) == len(g_file)
    np.testing.assert_array_equal(g_bag.lat_deg, g_file.lat_deg)
    np.testing.assert_allclose(g_bag.t_s, g_file.t_s, rtol=0, atol=1e-9)
    np.testing.assert_allclose(g_bag.accuracy_m, 2.5)
    np.testing.assert_array_equal(g_bag.lon_deg, g_file.lon_deg)
    np.testing.assert_array_equal(g_bag.height_m, g_file.height_m)
    m_file = evaluate(traj, g_file, cfg).metrics
    m_bag = evaluate(traj, g_bag, cfg).metrics
    # The fix times differ by float rounding only (1.4e-14 s: ns integers vs the GPX
    # reader's seconds). Sync and interval metrics then agree to ~1e-14 relative; the
    # first-n alignment is less well conditioned and was measured to move by 1e-8
    # relative for exactly this 1e-14 s change, so 1e-6 bounds rounding, not a bug.
    # The offset's second opinion weights fixes by their quality (README "Choosing the
    # offset"): the GPX's HDOP varies, the bag's 2.5 m covariance does not, so the weighted
    # cost and the weighted rigid fits differ by design (the offset itself is checked below).
    by_quality = {"sync_cost_weighted", "offset_position_rms_m", "offset_runner_up_s",
                  "offset_runner_up_cost_ratio", "offset_runner_up_position_rms_m"}
    for key, v in m_file.items():
        if isinstance(v, float) and key not in by_quality:
            assert m_bag[key] == pytest.approx(v, rel=1e-6, abs=1e-12, nan_ok=True), key
    assert m_bag["offset_s"] == pytest.approx(m_file["offset_s"], rel=1e-12)
    # nmea_msgs/Sentence: the same as the same sentences in a file
    (tmp_path / "s.nmea").write_text("\n".join(sentences) + "\n")
    want = read_nmea(tmp_path / "s.nmea")
    r = run_geovo("evaluate", "--poses", vo, "--frame-times", times, "--frame-step", 3,
                  "--gps", bag, "--out", tmp_path / "ev")
    assert_one_line_error(r, "found 2 GPS topics", "give --gps-topic")
    from geovo.io.gps import read_gps

    got = read_gps(bag, topic="/nmea_sentence")
    np.testing.assert_array_equal(got.lat_deg, want.lat_deg)
    np.testing.assert_array_equal(got.t_s, want.t_s)
    assert got.t0_utc == want.t0_utc
    r = run_geovo("evaluate", "--poses", vo, "--frame-times", times, "--frame-step", 3,
                  "--gps", bag, "--gps-topic", "/fix", "--out", tmp_path / "ev")
    assert r.returncode == 0, r.stderr
    m_cli = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert m_cli["offset_s"] == pytest.approx(m_file["offset_s"], abs=1e-9)
    # a bag topic is a gps degrade input like any other
    from geovo.sim.gps_degrade import DegradeOptions, degrade

    deg, truth = degrade(read_gps(bag, topic="/fix"), DegradeOptions(offset_s=2.5))
    assert truth.n_input == len(g_file) and deg.t0_utc == g_file.t0_utc + timedelta(seconds=3)


def test_bag_errors(bags, tmp_path):
    _, paths = bags
    assert_one_line_error(run_geovo("run", paths["ros1"], "--left-topic", "/nope",
                                    "--right-topic", "/stereo/right/image_raw"),
                          "'/nope' is not an image topic")
    assert_one_line_error(run_geovo("evaluate", "--poses", tmp_path / "x.txt", "--gps",
                                    paths["ros1"], "--frame-times", tmp_path / "t.txt"))
    (tmp_path / "junk.bag").write_bytes(b"not a bag at all")
    assert_one_line_error(run_geovo("bag", "info", tmp_path / "junk.bag"), "junk.bag")


# ----------------------------------------------------------------------------- bare files


def _bare(folder, dest_dir, name: str | None = None):
    """The storage file of a ROS 2 bag folder, copied alone (no metadata.yaml beside it)."""
    f = next(p for p in folder.iterdir() if p.suffix in (".mcap", ".db3"))
    dest_dir.mkdir(parents=True, exist_ok=True)
    out = dest_dir / (name or f.name)
    shutil.copy(f, out)
    return out


def _table_rows(stdout: str) -> list[str]:
    """bag info's topic rows (without the title that names the path)."""
    return [ln for ln in stdout.splitlines() if ln.startswith("│ /")]


@pytest.mark.parametrize("form", ["mcap", "sqlite3"])
def test_bare_storage_file_is_a_bag(bags, form, tmp_path):
    src, paths = bags
    bare = _bare(paths[form], tmp_path / "bare")
    assert not (bare.parent / "metadata.yaml").exists()
    # an odd extension: recognised by the magic bytes, read through a temporary symlink
    odd = _bare(paths[form], tmp_path / "odd", "recording.bin")
    before = sorted(p.name for p in tmp_path.rglob("*"))
    ref = open_sequence(paths[form])
    for path in (bare, odd):
        seq = open_sequence(path)
        assert isinstance(seq, RosbagSequence) and len(seq) == N
        np.testing.assert_array_equal(seq.timestamps_s, ref.timestamps_s)
        assert seq.camera == ref.camera
        for i in (0, N - 1):
            for got, want in zip(seq.load_pair(i), src.load_pair(i), strict=True):
                np.testing.assert_array_equal(got, want)
        seq.close()
    r_folder, r_bare, r_odd = (run_geovo("bag", "info", p) for p in (paths[form], bare, odd))
    for r in (r_folder, r_bare, r_odd):
        assert r.returncode == 0, r.stderr
    rows = _table_rows(r_folder.stdout)
    assert len(rows) == 4 and _table_rows(r_bare.stdout) == rows == _table_rows(r_odd.stdout)
    # nothing written beside the user's files (no metadata.yaml, journal or link left)
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


def test_run_on_bare_mcap_gives_folder_poses(bags, tmp_path):
    _, paths = bags
    bare = _bare(paths["mcap"], tmp_path / "bare", "k06.mcap")
    r = run_geovo("run", bare, "--max-frames", 3, "--out", tmp_path / "bare_run")
    assert r.returncode == 0, r.stderr
    run_to_dir(paths["mcap"], tmp_path / "folder_run", VOConfig(max_frames=3))
    ref = np.loadtxt(tmp_path / "folder_run" / "poses_kitti.txt")
    assert np.abs(ref[-1, [3, 7, 11]]).max() > 0.5  # the car moved
    np.testing.assert_allclose(np.loadtxt(tmp_path / "bare_run" / "poses_kitti.txt"), ref,
                               rtol=0, atol=1e-9)


def test_evaluate_gps_from_bare_bags(fer_bumble, tmp_path):
    gpx = read_gpx(fer_bumble / "gps_track.gpx")
    t0_ns = int(gpx.t0_utc.timestamp()) * 10**9 + gpx.t0_utc.microsecond * 1000
    for form in ("sqlite3", "mcap"):
        with BagWriter(tmp_path / f"gps_{form}", form) as wr:
            for i in range(len(gpx)):
                wr.add_navsatfix("/fix", t0_ns + int(round(gpx.t_s[i] * 1e9)), gpx.lat_deg[i],
                                 gpx.lon_deg[i], gpx.height_m[i], sigma_m=2.5)
    inputs = {"folder": tmp_path / "gps_sqlite3",
              "db3": _bare(tmp_path / "gps_sqlite3", tmp_path / "bare"),
              "mcap": _bare(tmp_path / "gps_mcap", tmp_path / "bare")}
    vo, times = fer_bumble / "vo" / "libviso2_lcd_corrected.txt", fer_bumble / "frame_times.txt"
    got = {}
    for key, gps in inputs.items():
        r = run_geovo("evaluate", "--poses", vo, "--frame-times", times, "--frame-step", 3,
                      "--gps", gps, "--out", tmp_path / f"ev_{key}")
        assert r.returncode == 0, r.stderr
        got[key] = json.loads((tmp_path / f"ev_{key}" / "metrics.json").read_text())
    numbers = {k: v for k, v in got["folder"].items() if isinstance(v, int | float)}
    assert "offset_s" in numbers and len(numbers) > 5
    for key in ("db3", "mcap"):  # the same fixes, so the same numbers, exactly
        assert {k: got[key][k] for k in numbers} == numbers, key


def test_damaged_bags_are_one_line(bags, tmp_path):
    _, paths = bags
    for form in ("mcap", "sqlite3"):
        data = _bare(paths[form], tmp_path / "src").read_bytes()
        cut = tmp_path / f"cut.{'mcap' if form == 'mcap' else 'db3'}"
        cut.write_bytes(data[: len(data) // 2])  # a recording killed half-way
        (tmp_path / "p.txt").write_text("".join(f"{i} {i} 0 0 0 0 0 1\n" for i in range(9)))
        commands = [("bag", "info", cut)]
        if form == "mcap":  # every command opens bags the same way: each once is enough
            commands += [("run", cut, "--out", tmp_path / "r"),
                         ("evaluate", "--poses", tmp_path / "p.txt", "--gps", cut,
                          "--out", tmp_path / "e")]
        for args in commands:
            assert_one_line_error(run_geovo(*args), str(cut),
                                  "cannot read ROS bag (truncated or corrupt?)")
    (tmp_path / "junk.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 40)
    assert_one_line_error(run_geovo("bag", "info", tmp_path / "junk.mcap"), "junk.mcap",
                          "cannot read ROS bag")
    # an SQLite file that is not a bag, under another extension, is not taken for one
    import sqlite3

    con = sqlite3.connect(tmp_path / "other.gpkg")
    con.execute("CREATE TABLE features (id INTEGER)")
    con.commit()
    con.close()
    assert_one_line_error(run_geovo("bag", "info", tmp_path / "other.gpkg"),
                          "other.gpkg: not a ROS bag")


def test_corruption_found_while_streaming_is_one_line(tmp_path):
    from rosbags.highlevel import AnyReader

    from geovo.errors import DataError
    from geovo.io.bag import topic_infos, typestore

    with BagWriter(tmp_path / "g", "mcap") as wr:
        for i in range(5):
            wr.add_navsatfix("/fix", T0_NS + i * 10**9, 45.0 + 1e-5 * i, 16.0, 100.0)
    good = _bare(tmp_path / "g", tmp_path / "bare").read_bytes()
    bad = tmp_path / "bad.mcap"
    # the first single-byte flip that rosbags opens but fails on while streaming (found
    # with rosbags itself, so the test does not depend on its writer's layout)
    for pos in range(8, len(good) - 8):
        b = bytearray(good)
        b[pos] ^= 0xFF
        bad.write_bytes(bytes(b))
        try:
            reader = AnyReader([bad], default_typestore=typestore())
            reader.open()
        except Exception:
            continue
        try:
            for _ in reader.messages():
                pass
        except Exception:
            break
        finally:
            reader.close()
    else:
        pytest.fail("no corruption that fails while streaming")
    with pytest.raises(DataError, match=r"bad.mcap: cannot read ROS bag messages \(truncated "
                       r"or corrupt\?\)"):
        topic_infos(bad)
    assert_one_line_error(run_geovo("bag", "info", bad), "bad.mcap", "cannot read ROS bag")


def test_broken_metadata_yaml_is_one_line(bags, tmp_path):
    """Issue 21, class 6: a ROS 2 bag folder whose metadata.yaml is not valid YAML (or not a
    rosbag2 one) gives one line naming the bag, for every command that opens it."""
    import shutil

    _, paths = bags
    for name, text in (("syntax", "rosbag2_bagfile_information: [\n  version: 5\n"),
                       ("shape", "just a string\n")):
        folder = tmp_path / name
        shutil.copytree(paths["sqlite3"], folder)
        (folder / "metadata.yaml").write_text(text)
        for args in (("bag", "info", folder), ("run", folder, "--out", tmp_path / "r")):
            assert_one_line_error(run_geovo(*args), str(folder), "cannot read ROS bag")
