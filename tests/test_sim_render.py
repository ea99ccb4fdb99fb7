"""Renderer: stereo geometry of the images (checked with OpenCV trackers) and texture quality."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from geovo.sim.camera import make_camera
from geovo.sim.config import DriveConfig, MotionConfig, RenderConfig, RigConfig
from geovo.sim.drive import simulate_drive
from geovo.sim.render import make_scene, render_stereo, render_view_depth


@pytest.fixture(scope="module")
def drive():
    cfg = DriveConfig(motion=MotionConfig(**(DriveConfig().motion.model_dump()
                                             | {"duration_s": 3.0})))
    data = simulate_drive(cfg)
    scene = make_scene(data.street, RenderConfig(), np.random.default_rng(0))
    return data, scene


def _lk(a: np.ndarray, b: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(
        a, b, pts, None, winSize=(21, 21), maxLevel=3,
        criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3),
    )
    back, st2, _ = cv2.calcOpticalFlowPyrLK(b, a, nxt, None, winSize=(21, 21), maxLevel=3)
    ok = (st[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm(back - pts, axis=2)[:, 0] < 0.1)
    return nxt[:, 0, :], ok


def test_stereo_disparity_is_f_b_over_depth(drive):
    """OpenCV's LK tracker, left -> right, sees the disparity f b / Z of the rendered depth.

    Tolerance 0.25 px: LK on noise-free textures is good to ~0.1 px; depth varies inside the
    21 px window (road, wall edges), which the median over hundreds of points absorbs.
    """
    data, scene = drive
    cam = data.camera
    pose = data.poses_world[10]
    left, depth = render_view_depth(scene, pose, cam)
    right_pose = pose.copy()
    right_pose[:3, 3] += cam.baseline_m * pose[:3, 0]
    right, _ = render_view_depth(scene, right_pose, cam)
    l8, r8 = (np.clip(np.rint(x), 0, 255).astype(np.uint8) for x in (left, right))
    pts = cv2.goodFeaturesToTrack(l8, 800, 0.01, 8).astype(np.float32)
    nxt, ok = _lk(l8, r8, pts)
    p = pts[:, 0, :]
    assert ok.sum() > 200
    d_meas = (p[:, 0] - nxt[:, 0])[ok]
    z = depth[np.rint(p[ok, 1]).astype(int), np.rint(p[ok, 0]).astype(int)]
    d_true = np.where(z < 1e29, cam.f_px * cam.baseline_m / z, 0.0)
    err = np.abs(d_meas - d_true)
    assert np.median(err) < 0.1
    assert np.mean(err < 0.25) > 0.85
    # vertical flow between rectified images is zero
    assert np.median(np.abs(p[ok, 1] - nxt[ok, 1])) < 0.05
    # the sky panorama is at infinity: its features have zero disparity
    sky = z >= 1e29
    if sky.sum() >= 10:
        assert np.median(np.abs(d_meas[sky])) < 0.05


def test_temporal_flow_matches_the_motion(drive):
    """Points tracked from frame k to k+3 land where the depth + true motion project them."""
    data, scene = drive
    cam = data.camera
    pa, pb = data.poses_world[20], data.poses_world[23]
    img_a, depth = render_view_depth(scene, pa, cam)
    img_b, _ = render_view_depth(scene, pb, cam)
    a8, b8 = (np.clip(np.rint(x), 0, 255).astype(np.uint8) for x in (img_a, img_b))
    pts = cv2.goodFeaturesToTrack(a8, 800, 0.01, 8).astype(np.float32)
    nxt, ok = _lk(a8, b8, pts)
    p = pts[ok, 0, :]
    z = depth[np.rint(p[:, 1]).astype(int), np.rint(p[:, 0]).astype(int)]
    ray = np.column_stack([(p[:, 0] - cam.cx_px) / cam.f_px, (p[:, 1] - cam.cy_px) / cam.f_px,
                           np.ones(len(p))])
    finite = z < 1e29
    xa = np.where(finite[:, None], ray * np.where(finite, z, 1.0)[:, None], ray)
    w = finite.astype(float)
    rel = np.linalg.inv(pb) @ pa  # camera a -> camera b
    xb = xa @ rel[:3, :3].T + w[:, None] * rel[:3, 3]
    uv = cam.f_px * xb[:, :2] / xb[:, 2:3] + np.array([cam.cx_px, cam.cy_px])
    err = np.linalg.norm(uv - nxt[ok], axis=1)
    assert ok.sum() > 200
    # 0.3 px: LK's window is perspective-warped by 3 frames of forward motion (road close by)
    assert np.median(err) < 0.3


def test_texture_is_locally_unique(drive):
    """No repeating pattern: at the corners a tracker would pick, a 15x15 patch matches
    itself clearly better than anything else within a +-50 px search window (OpenCV
    normalised cross-correlation; shifts overlapping the patch by more than half excluded)."""
    data, scene = drive
    second = []
    for k in (0, 40, 70):
        left, _ = render_stereo(scene, data.poses_world[k], data.camera, 0.0, 0)
        corners = cv2.goodFeaturesToTrack(left, 300, 0.01, 10)[:, 0, :]
        for x, y in np.rint(corners).astype(int):
            if not (57 <= y < 480 - 58 and 57 <= x < 640 - 58):
                continue
            patch = left[y - 7:y + 8, x - 7:x + 8]
            win = left[y - 57:y + 58, x - 57:x + 58]
            ncc = cv2.matchTemplate(win, patch, cv2.TM_CCOEFF_NORMED)
            c = ncc.shape[0] // 2
            ncc[c - 7:c + 8, c - 7:c + 8] = -1
            second.append(ncc.max())
    second = np.array(second)
    assert second.size >= 300
    # A periodic texture repeats whole patches: second peaks ~1.0 at nearly every corner.
    # Here only corners on a long straight edge (rectangle side, skyline) find a near copy
    # (shifted along the edge): a few percent.
    assert np.mean(second > 0.95) < 0.05
    # typical corners: the best other match is far from a copy (1/f noise is smooth, and
    # rectangle corners all share an L shape, so ~0.75 rather than ~0.3)
    assert np.median(second) < 0.85


def test_same_inputs_same_pixels(drive):
    data, scene = drive
    cam = make_camera(RigConfig())
    a = render_stereo(scene, data.poses_world[5], cam, 1.0, 3)
    b = render_stereo(scene, data.poses_world[5], cam, 1.0, 3)
    c = render_stereo(scene, data.poses_world[5], cam, 1.0, 4)
    assert a[0].dtype == np.uint8 and a[0].shape == (480, 640)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    # another noise key: another noise realisation on the same picture. sigma 1 grey level
    # then rounding: the two differ by a difference of two rounded N(mu, 1), sd ~1.4-1.5
    d = a[0].astype(float) - c[0].astype(float)
    assert 1.2 < d.std() < 1.7 and abs(d.mean()) < 0.05


def test_mip_levels_keep_the_texture_in_place():
    """Every pyramid level samples the same texture position as level 0.

    A texture that slides when the mip level changes (pyrDown centres texel i of a level on
    texel 2i of the level below) makes surfaces creep across the image as the camera nears
    them: ~0.03 px per frame of motion no geometry explains, a steady VO pitch drift. A
    low-frequency sinusoid survives pyrDown almost unattenuated, so its phase measured at
    each level must match level 0's; the slide would be (2^l - 1) / 2 texels (0.5, 1.5,
    3.5 at levels 1-3). Tolerance 0.05 texel: sampling 256 points of a 64-texel period
    fits the phase to far better than that.
    """
    from geovo.sim.render import _mip, _trilinear

    n = 256
    x = np.arange(n)
    period = 64.0
    tile = np.tile(np.sin(2 * np.pi * (x + 0.5) / period), (n, 1))  # texel j centred j + 0.5
    tex = _mip(tile, 40.0)
    u = np.linspace(0.0, float(n), 512, endpoint=False) + 0.3
    basis = np.column_stack([np.sin(2 * np.pi * u / period), np.cos(2 * np.pi * u / period),
                             np.ones_like(u)])

    def phase(level: float) -> float:
        vals = np.array([_trilinear(tex.data, tex.meta, ui, 100.5, level) for ui in u])
        a, b, _ = np.linalg.lstsq(basis, vals, rcond=None)[0]
        return float(np.arctan2(b, a)) * period / (2 * np.pi)  # texels

    p0 = phase(0.0)
    for level in (1.0, 2.0, 3.0, 1.5):
        assert abs(phase(level) - p0) < 0.05, level


def test_sky_is_interpolated_in_both_directions(drive):
    """The panorama at infinity is a continuous function of the ray direction.

    Sampling its rows nearest-neighbour (as the first renderer did) moves the skyline in
    0.55 px steps under pitch: zero-disparity features, which carry the VO's rotation,
    then follow the grid instead of the camera. Here the panorama is replaced by
    128 + A sin(2 pi sv / P) + A sin(2 pi su / P) of its texel coordinates (texel j centred
    on j + 0.5) and a long lens (f = 2000 px: a pixel is finer than a texel, so level 0
    alone is read) looks up into it. Each pixel must equal that function at its ray: the
    bilinear lookup errs by at most h^2 max|f''| / 8 = A (2 pi / P)^2 / 8 per term
    (h = 1 texel), 0.48 grey levels for both terms with A = 50, P = 32; a nearest row errs
    by up to A (2 pi / P) / 2 = 4.9.
    """
    import dataclasses

    from geovo.sim.render import _SKY_EL_HI, _SKY_EL_LO, _pyramid
    from geovo.types import StereoCamera

    data, scene = drive
    h_tx, w_tx, amp, period = 1024, 4096, 50.0, 32.0
    jj, ii = np.mgrid[0:h_tx, 0:w_tx] + 0.5
    tex = 128 + amp * np.sin(2 * np.pi * jj / period) + amp * np.sin(2 * np.pi * ii / period)
    empty = np.zeros((0, 3))
    sky_only = dataclasses.replace(
        scene, sky=_pyramid(tex.astype(np.float32)), q_origin=empty, q_u=empty, q_n=empty,
        q_len=np.zeros(0), q_h=np.zeros(0), q_tex_u=np.zeros(0), q_tex_v=np.zeros(0),
        q_gain=np.zeros(0))
    cam = StereoCamera(2000.0, 160.3, 120.7, 0.12, 320, 240)
    # camera z (optical axis) 35 deg above the horizon, x to the right, y down
    el, yaw = np.radians(35.0), np.radians(20.0)
    fwd = np.array([np.cos(el) * np.cos(yaw), np.cos(el) * np.sin(yaw), np.sin(el)])
    right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([right, np.cross(fwd, right), fwd])
    pose[:3, 3] = [0.0, 0.0, 1.5]
    img, depth = render_view_depth(sky_only, pose, cam)
    assert np.all(depth > 1e29)  # every pixel sees the sky
    vv, uu = np.mgrid[0:cam.height_px, 0:cam.width_px].astype(float)
    rays = np.stack([(uu - cam.cx_px) / cam.f_px, (vv - cam.cy_px) / cam.f_px,
                     np.ones_like(uu)], -1) @ pose[:3, :3].T
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    su = (np.arctan2(rays[..., 1], rays[..., 0]) / (2 * np.pi)) % 1.0 * w_tx
    s_lo, s_hi = np.sin(np.radians(_SKY_EL_LO)), np.sin(np.radians(_SKY_EL_HI))
    sv = (s_hi - rays[..., 2]) / (s_hi - s_lo) * h_tx
    want = 128 + amp * np.sin(2 * np.pi * sv / period) + amp * np.sin(2 * np.pi * su / period)
    bound = 2 * amp * (2 * np.pi / period) ** 2 / 8
    assert np.abs(img - want).max() < bound + 0.05  # + float32 and fastmath rounding
