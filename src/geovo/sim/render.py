"""A ray-casting renderer of the synthetic street: textured road, facade quads, distant sky.

Per pixel (numba) the ray hits the road plane z = 0, the nearest facade quad
(the same quads as the point cloud), or nothing, in which case it sees a
panorama at infinity (skyline + sky, indexed by direction, so it carries
zero-disparity texture exactly like the distant points). Textures:
- band-limited random noise made periodic by FFT synthesis, plus random
  rectangles (sharp corners for a feature detector);
- one large periodic tile per surface class (2048 texels = 82 m at 4 cm) with a
  random texture offset per building block, so no pattern repeats within the
  few hundred pixels a tracker searches;
- a mip pyramid with trilinear lookup chosen from the pixel footprint, so
  far / grazing surfaces are low-passed instead of shimmering; the sky panorama
  too (equal-area, so the level follows from the pixel's solid angle).
A dense check that the images move as the geometry says (no tracker involved) is
benchmarks/bench_sim_motion.py.
Output: 8-bit rectified stereo pairs (left camera at the pose, right camera
`baseline_m` along its x axis) with Gaussian sensor noise.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numba
import numpy as np
from numba import njit, prange

from geovo.errors import ConfigError
from geovo.sim.config import RenderConfig
from geovo.sim.world import Street
from geovo.types import StereoCamera

# texels; a power of two keeps every pyramid level exactly periodic and lets the lookup
# wrap with a bit mask
_TILE = 2048
_SKY_W, _SKY_H = 4096, 1024  # panorama: 360 deg x (_SKY_EL_LO .. _SKY_EL_HI)
_SKY_EL_LO, _SKY_EL_HI = -10.0, 80.0
_CULL_RANGE_M = 300.0


@dataclass(frozen=True)
class MipTexture:
    """All pyramid levels of one periodic tile, flattened, with per-level (offset, w, h)."""

    data: np.ndarray  # float32 (sum of level sizes,)
    meta: np.ndarray  # int64 (L, 3)


@dataclass(frozen=True)
class Scene:
    """Everything the kernel needs that does not change from frame to frame."""

    road: MipTexture
    facade: MipTexture
    sky: MipTexture  # panorama (_SKY_H, _SKY_W) at level 0
    texel_m: float
    q_origin: np.ndarray
    q_u: np.ndarray
    q_n: np.ndarray
    q_len: np.ndarray
    q_h: np.ndarray
    q_tex_u: np.ndarray  # texture offset along [m] (continuous per side + random per block)
    q_tex_v: np.ndarray  # texture offset up [m]
    q_gain: np.ndarray  # brightness factor per quad (blocks differ)


def _periodic_noise(white: np.ndarray, beta: float, kmin: float) -> np.ndarray:
    """Zero-mean unit-sigma periodic noise from white noise: amplitude ~ k^-beta for k >= kmin
    cycles per width."""
    h, w = white.shape
    spec = np.fft.rfft2(white)
    ky = np.fft.fftfreq(h)[:, None] * w  # in cycles per width on both axes
    kx = np.fft.rfftfreq(w)[None, :] * w
    k = np.hypot(kx, ky)
    env = np.where(k >= kmin, np.maximum(k, 1.0) ** (-beta), 0.0)
    # keep texture coarser than ~2 texels: bilinear lookups then stay alias-free
    env *= np.exp(-((k / (0.25 * w)) ** 2))
    out = np.fft.irfft2(spec * env, s=(h, w))
    return (out - out.mean()) / out.std()


def _draw_rectangles(shape: tuple[int, int], rng: np.random.Generator, n: int,
                     size_tx: tuple[int, int]) -> list[tuple[int, int, int, int, float]]:
    """(x, y, w, h, value) of random solid rectangles, away from the border so a tile stays
    periodic."""
    th, tw = shape
    rects = []
    for _ in range(n):
        w, h = rng.integers(size_tx[0], size_tx[1], size=2)
        x = int(rng.integers(0, tw - w - 1))
        y = int(rng.integers(0, th - h - 1))
        rects.append((x, y, int(w), int(h), float(rng.normal(0.0, 1.6))))
    return rects


def _paint(tile: np.ndarray, rects: list[tuple[int, int, int, int, float]]) -> np.ndarray:
    out = tile.copy()
    for x, y, w, h, value in rects:
        out[y:y + h, x:x + w] = value
    return out


def _mip(tile: np.ndarray, sigma: float) -> MipTexture:
    return _pyramid(np.clip(128.0 + sigma * tile, 0, 255).astype(np.float32))


def _pyramid(img: np.ndarray) -> MipTexture:
    """cv2.pyrDown levels (wrapping at the borders: the tiles are periodic) of a 2^n image."""
    levels = [img]
    while min(levels[-1].shape) > 8 and levels[-1].shape[0] % 2 == 0:
        levels.append(cv2.pyrDown(levels[-1], borderType=cv2.BORDER_WRAP))
    meta, off = [], 0
    for lv in levels:
        meta.append((off, lv.shape[1], lv.shape[0]))
        off += lv.size
    return MipTexture(np.concatenate([lv.ravel() for lv in levels]), np.array(meta, np.int64))


def _surface(rng: np.random.Generator, sigma: float, n_rect: int, rect_tx: tuple[int, int],
             beta: float = 1.0) -> Callable[[], MipTexture]:
    """Draws the random numbers of a surface texture now; the returned job computes it."""
    white = rng.standard_normal((_TILE, _TILE))
    rects = _draw_rectangles((_TILE, _TILE), rng, n_rect, rect_tx)
    return lambda: _mip(_paint(_periodic_noise(white, beta=beta, kmin=2.0), rects), sigma)


def _sky(rng: np.random.Generator, sigma: float) -> Callable[[], MipTexture]:
    """Panorama: textured skyline (distant city / hills) under a smooth bright sky.

    Draws the random numbers now; the returned job computes the image."""
    az = np.arange(_SKY_W)
    prof = np.zeros(_SKY_W)
    for k in range(1, 40):  # periodic random skyline, 2..12 deg
        prof += rng.normal(0, 1.0 / k) * np.cos(2 * np.pi * k * az / _SKY_W + rng.uniform(0, 6.3))
    prof = 7.0 + 5.0 * prof / np.abs(prof).max()
    white = rng.standard_normal((_SKY_H, _SKY_W))
    rects = _draw_rectangles((_SKY_H, _SKY_W), rng, 600, (3, 20))

    def job() -> np.ndarray:
        # rows are uniform in sin(elevation): the kernel then needs no asin per pixel
        s_lo, s_hi = math.sin(math.radians(_SKY_EL_LO)), math.sin(math.radians(_SKY_EL_HI))
        el = np.degrees(np.arcsin(s_hi - (np.arange(_SKY_H) + 0.5) * (s_hi - s_lo) / _SKY_H))
        noise = _paint(_periodic_noise(white, beta=1.0, kmin=4.0), rects)
        ground = 95.0 + 0.7 * sigma * noise
        sky = 205.0 + 25.0 * np.clip((el[:, None] - 10) / 60, 0, 1) + 0.12 * sigma * noise
        img = np.where(el[:, None] < prof[None, :], ground, sky)
        # a pyramid like the surfaces': a texel is ~0.09 deg, finer than a pixel of most
        # rigs (0.12 deg at f = 491 px), so unfiltered lookups alias and the skyline's
        # zero-disparity features move by less or more than the rotation between frames.
        # Vertical wrap-around only touches the rows at -10 and 80 deg, which a camera
        # over the road never sees (the road plane covers everything below the horizon)
        return _pyramid(np.clip(img, 0, 255).astype(np.float32))

    return job


def make_scene(street: Street, cfg: RenderConfig, rng: np.random.Generator) -> Scene:
    """Textures and facade quad parameters of a street (one-off, ~1-2 s)."""
    sig = cfg.contrast
    # asphalt: flatter spectrum (more fine grain) than facades. Facades keep a 1/f spectrum:
    # finer grain changes look too much with scale, and geovo's VO then lost the road at
    # 15 m/s with key-frame step 3 (64 of 334 key-frames failed vs 0 with 1/f)
    jobs = [_surface(rng, 0.6 * sig, 1600, (3, 20), beta=0.6),
            _surface(rng, sig, 2000, (6, 60), beta=1.0),
            _sky(rng, sig)]
    # the random numbers are drawn above, in a fixed order; the FFTs and filtering (numpy
    # and cv2 release the GIL) then run on every render thread: same textures, ~1.5x faster
    with ThreadPoolExecutor(max_workers=min(len(jobs), active_threads())) as pool:
        road, facade, sky = pool.map(lambda job: job(), jobs)
    f = street.facades
    q = len(f)
    # one random texture offset and brightness per building block (its quads stay continuous
    # along the side through tex_u0), so neighbouring buildings never look alike
    block = np.arange(q) if f.block is None else f.block
    n_b = int(block.max()) + 1 if q else 0
    tex_u = f.tex_u0_m + rng.uniform(0, 1000.0, size=n_b)[block] if q else np.zeros(0)
    tex_v = rng.uniform(0, 1000.0, size=n_b)[block] if q else np.zeros(0)
    gain = rng.uniform(0.75, 1.15, size=n_b)[block] if q else np.zeros(0)
    return Scene(
        road=road, facade=facade, sky=sky, texel_m=cfg.texel_m,
        q_origin=f.origin_m, q_u=f.u_axis, q_n=f.normal, q_len=f.length_m, q_h=f.height_m,
        q_tex_u=np.asarray(tex_u, float), q_tex_v=np.asarray(tex_v, float),
        q_gain=np.asarray(gain, float),
    )


@njit(cache=True, inline="always", error_model="numpy", fastmath=True)
def _bilinear(data, meta, lvl, u, v):
    off, w, h = meta[lvl, 0], meta[lvl, 1], meta[lvl, 2]
    # Texel i of level l is centred at i + 0.5 / 2^l (in level-l texels): cv2.pyrDown
    # centres its output texel i on input texel 2i, not between 2i and 2i+1, so each level
    # sits half a texel of the level below further left. Without this the texture slides
    # by (2^l - 1) / 2 level-0 texels as the mip level changes with distance: image motion
    # no geometry explains, which a VO reads as a steady pitch drift (~0.03 px per frame).
    c = 0.5 / (1 << lvl)
    # power-of-two tiles: wrap with a bit mask (no division or modulo in the hot loop)
    x = u - c
    y = v - c
    x0 = math.floor(x)
    y0 = math.floor(y)
    fx = x - x0
    fy = y - y0
    xi0 = int(x0) & (w - 1)
    yi0 = int(y0) & (h - 1)
    xi1 = (xi0 + 1) & (w - 1)
    yi1 = (yi0 + 1) & (h - 1)
    r0 = off + yi0 * w
    r1 = off + yi1 * w
    a = data[r0 + xi0]
    b = data[r0 + xi1]
    c = data[r1 + xi0]
    d = data[r1 + xi1]
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


@njit(cache=True, inline="always", error_model="numpy", fastmath=True)
def _trilinear(data, meta, u0, v0, level):
    """Lookup at texel coords (u0, v0) of level 0, blended between two pyramid levels."""
    n_lv = meta.shape[0]
    if level < 0.0:
        level = 0.0
    if level > n_lv - 1.0:
        level = n_lv - 1.0
    l0 = int(math.floor(level))
    l1 = min(l0 + 1, n_lv - 1)
    t = level - l0
    s0 = 1.0 / (1 << l0)
    s1 = 1.0 / (1 << l1)
    a = _bilinear(data, meta, l0, u0 * s0, v0 * s0)
    if t <= 1e-6:
        return a
    b = _bilinear(data, meta, l1, u0 * s1, v0 * s1)
    return a * (1 - t) + b * t


@njit(cache=True, inline="always", error_model="numpy", fastmath=True)
def _ray(r_wc, f, cx, cy, r, c):
    xc = (c - cx) / f  # pixel centres at integer coordinates, as in projection
    yc = (r - cy) / f
    dx = r_wc[0, 0] * xc + r_wc[0, 1] * yc + r_wc[0, 2]
    dy = r_wc[1, 0] * xc + r_wc[1, 1] * yc + r_wc[1, 2]
    dz = r_wc[2, 0] * xc + r_wc[2, 1] * yc + r_wc[2, 2]
    return dx, dy, dz


@njit(cache=True, error_model="numpy", fastmath=True, parallel=True, nogil=True)
def _render_kernel(
    r_wc, o, f, cx, cy, height, width, texel,
    road, road_meta, fac, fac_meta,
    q_origin, q_u, q_n, q_len, q_h, q_tex_u, q_tex_v, q_gain, q_box,
    sky, sky_meta, sky_sin_lo, sky_sin_hi,
):
    """Ray casting: nearest hit (road, then each quad over its image box), then shading.

    Rows are independent (prange, interleaved over the threads): each row does the road,
    then every quad whose box covers it in quad order, then shading, so the image is the
    same bit for bit on any number of threads. Returns the image and the hit parameter t,
    which is the camera z-depth (rays K^-1 (u,v,1)).
    """
    best = np.empty((height, width))
    out = np.empty((height, width), np.float32)
    sky_w, sky_h = sky_meta[0, 1], sky_meta[0, 2]
    sky_texel_sr = 2 * math.pi * (sky_sin_hi - sky_sin_lo) / (sky_w * sky_h)
    n_q = q_origin.shape[0]
    # prange hands each thread one contiguous block of i; row r = i * stride mod height
    # (stride coprime to height) spreads every block over the whole image, so no thread
    # gets only the cheap sky rows or only the busy facade rows
    stride = 1
    for s in (7, 11, 13, 17, 19, 23):
        if math.gcd(s, height) == 1 and s < height:
            stride = s
            break
    for i in prange(height):
        r = (i * stride) % height
        hit = np.empty(width, np.int64)  # -1 sky, -2 road, >= 0 quad
        for c in range(width):
            best[r, c] = 1e30
            hit[c] = -1
            dx, dy, dz = _ray(r_wc, f, cx, cy, r, c)
            if dz < -1e-12:
                best[r, c] = -o[2] / dz
                hit[c] = -2
        for q in range(n_q):
            if r < q_box[q, 0] or r >= q_box[q, 1]:
                continue
            num = q_n[q, 0] * (q_origin[q, 0] - o[0]) + q_n[q, 1] * (q_origin[q, 1] - o[1])
            for c in range(q_box[q, 2], q_box[q, 3]):
                dx, dy, dz = _ray(r_wc, f, cx, cy, r, c)
                den = q_n[q, 0] * dx + q_n[q, 1] * dy
                if abs(den) < 1e-12:
                    continue
                t = num / den
                if t <= 0.0 or t >= best[r, c]:
                    continue
                hx = o[0] + t * dx - q_origin[q, 0]
                hy = o[1] + t * dy - q_origin[q, 1]
                hz = o[2] + t * dz
                a = hx * q_u[q, 0] + hy * q_u[q, 1]
                if a < 0.0 or a > q_len[q] or hz < 0.0 or hz > q_h[q]:
                    continue
                best[r, c] = t
                hit[c] = q
        for c in range(width):
            dx, dy, dz = _ray(r_wc, f, cx, cy, r, c)
            dn = math.sqrt(dx * dx + dy * dy + dz * dz)
            h = hit[c]
            if h == -1:
                # equal-area panorama (columns uniform in azimuth, rows in sin(elevation)),
                # so every texel subtends the same solid angle; a pixel subtends
                # 1 / (f^2 dn^3): the mip level follows from their ratio, bilinear in both
                # axes (nearest rows made the skyline move in 0.55 px steps under pitch)
                az = math.atan2(dy, dx)
                su = (az / (2 * math.pi)) % 1.0 * sky_w
                sv = (sky_sin_hi - dz / dn) / (sky_sin_hi - sky_sin_lo) * sky_h
                level = 0.5 * math.log2(1.0 / (f * f * dn * dn * dn * sky_texel_sr))
                out[r, c] = _trilinear(sky, sky_meta, su, sv, level)
                continue
            t = best[r, c]
            hx = o[0] + t * dx
            hy = o[1] + t * dy
            hz = o[2] + t * dz
            if h == -2:
                cos_inc = -dz / dn
            else:
                cos_inc = abs(q_n[h, 0] * dx + q_n[h, 1] * dy) / dn
            # pixel footprint on the surface, geometric mean of the two axes
            foot = t * dn / (f * math.sqrt(max(cos_inc, 1e-3)))
            level = math.log2(max(foot / texel, 1e-6))
            if h == -2:
                u0 = hx / texel
                v0 = hy / texel
                out[r, c] = 0.8 * _trilinear(road, road_meta, u0, v0, level)
            else:
                a = (hx - q_origin[h, 0]) * q_u[h, 0] + (hy - q_origin[h, 1]) * q_u[h, 1]
                u0 = (q_tex_u[h] + a) / texel
                v0 = (q_tex_v[h] + hz) / texel
                out[r, c] = q_gain[h] * _trilinear(fac, fac_meta, u0, v0, level)
    return out, best


def max_threads() -> int:
    """Threads numba may use here (NUMBA_NUM_THREADS, default the number of cores)."""
    return int(numba.config.NUMBA_NUM_THREADS)


def active_threads() -> int:
    """Threads the renderer uses now (inside `render_threads(n)`: n)."""
    return int(numba.get_num_threads())


@contextlib.contextmanager
def render_threads(n: int | None) -> Iterator[int]:
    """Render with `n` threads (None: all) inside the block; the images do not depend on n."""
    top = max_threads()
    if n is not None and n < 1:
        raise ConfigError(f"workers: expected at least 1 render thread, found {n}")
    use = top if n is None else min(n, top)
    before = numba.get_num_threads()
    numba.set_num_threads(use)
    try:
        yield use
    finally:
        numba.set_num_threads(before)


@contextlib.contextmanager
def interruptible() -> Iterator[Callable[[], None]]:
    """Ctrl-C during rendering: noted by a handler, raised as KeyboardInterrupt by `check()`.

    A SIGINT whose default handler raises inside a numba kernel comes back as
    SystemError ("returned a result with an exception set"); deferring it to the
    next check between frames keeps the interrupt a clean KeyboardInterrupt.
    """
    hit: list[int] = []

    def check() -> None:
        if hit:
            raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield check  # signals are delivered to the main thread only
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: hit.append(signum))
    try:
        yield check
    finally:
        signal.signal(signal.SIGINT, previous)
    check()


def _quad_corners(scene: Scene) -> np.ndarray:
    base = scene.q_origin
    ends = base + scene.q_len[:, None] * scene.q_u
    up = np.array([0.0, 0.0, 1.0])
    # in polygon order: bottom start, bottom end, top end, top start
    return np.stack(
        [base, ends, ends + scene.q_h[:, None] * up, base + scene.q_h[:, None] * up], axis=1
    )


def _image_boxes(
    scene: Scene, pose_wc: np.ndarray, cam: StereoCamera
) -> tuple[np.ndarray, np.ndarray]:
    """Quads that may be seen and their pixel boxes [r0, r1) x [c0, c1).

    Each quad polygon is clipped to the near plane before projection, so a quad
    passing beside the camera gets a tight box instead of the whole image; boxes
    are what keep the per-pixel work proportional to the visible area.
    """
    if scene.q_origin.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros((0, 4), np.int64)
    o = pose_wc[:3, 3]
    xc = (_quad_corners(scene) - o) @ pose_wc[:3, :3]  # (Q, 4, 3) camera coordinates
    near_m = 0.05
    # clip every quad polygon against z = near_m (vectorised Sutherland-Hodgman): keep the
    # corners in front, add the crossing point of every edge that crosses the plane
    a, b = xc, np.roll(xc, -1, axis=1)
    za, zb = a[..., 2], b[..., 2]
    crosses = (za > near_m) != (zb > near_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(crosses, (near_m - za) / (zb - za), 0.0)
    cut = a + s[..., None] * (b - a)
    pts = np.concatenate([a, cut], axis=1)  # (Q, 8, 3)
    valid = np.concatenate([za > near_m, crosses], axis=1)
    z = np.where(valid, pts[..., 2], 1.0)
    u = cam.f_px * pts[..., 0] / z + cam.cx_px
    v = cam.f_px * pts[..., 1] / z + cam.cy_px
    inf = np.inf
    c0 = np.floor(np.where(valid, u, inf).min(axis=1)) - 1
    c1 = np.ceil(np.where(valid, u, -inf).max(axis=1)) + 2
    r0 = np.floor(np.where(valid, v, inf).min(axis=1)) - 1
    r1 = np.ceil(np.where(valid, v, -inf).max(axis=1)) + 2
    near = np.linalg.norm(xc, axis=2).min(axis=1) < _CULL_RANGE_M
    keep = valid.any(axis=1) & near
    c0 = np.clip(c0, 0, cam.width_px)
    c1 = np.clip(c1, 0, cam.width_px)
    r0 = np.clip(r0, 0, cam.height_px)
    r1 = np.clip(r1, 0, cam.height_px)
    keep &= (c0 < c1) & (r0 < r1)
    idx = np.flatnonzero(keep)
    boxes = np.column_stack([r0[idx], r1[idx], c0[idx], c1[idx]]).astype(np.int64)
    return idx.astype(np.int64), boxes


def render_view(scene: Scene, pose_wc: np.ndarray, cam: StereoCamera) -> np.ndarray:
    """Float32 noise-free grey image of one camera with camera-to-world pose `pose_wc`."""
    return render_view_depth(scene, pose_wc, cam)[0]


def render_view_depth(
    scene: Scene, pose_wc: np.ndarray, cam: StereoCamera
) -> tuple[np.ndarray, np.ndarray]:
    """(image float32, z-depth in metres, 1e30 where the sky at infinity is seen).

    The ray parameter is the camera z-depth because rays are cast as K^-1 (u, v, 1).
    """
    idx, boxes = _image_boxes(scene, pose_wc, cam)
    try:
        return _call_kernel(idx, boxes, scene, pose_wc, cam)
    except SystemError as err:
        # Ctrl-C while numba code runs surfaces as SystemError("... returned a result
        # with an exception set") caused by the KeyboardInterrupt: give the interrupt back.
        cause: BaseException | None = err
        for _ in range(8):  # numba may wrap it twice (dispatcher, unpickle)
            cause = cause.__cause__ or cause.__context__ if cause is not None else None
            if isinstance(cause, KeyboardInterrupt):
                raise KeyboardInterrupt from None
        raise


def _call_kernel(idx, boxes, scene: Scene, pose_wc: np.ndarray, cam: StereoCamera):
    return _render_kernel(
        np.ascontiguousarray(pose_wc[:3, :3]), np.ascontiguousarray(pose_wc[:3, 3]),
        float(cam.f_px), float(cam.cx_px), float(cam.cy_px), int(cam.height_px),
        int(cam.width_px), float(scene.texel_m),
        scene.road.data, scene.road.meta, scene.facade.data, scene.facade.meta,
        np.ascontiguousarray(scene.q_origin[idx]), np.ascontiguousarray(scene.q_u[idx]),
        np.ascontiguousarray(scene.q_n[idx]), scene.q_len[idx], scene.q_h[idx],
        scene.q_tex_u[idx], scene.q_tex_v[idx], scene.q_gain[idx], boxes,
        scene.sky.data, scene.sky.meta, math.sin(math.radians(_SKY_EL_LO)),
        math.sin(math.radians(_SKY_EL_HI)),
    )


def noise_key(seed: int, *stream: int) -> int:
    """64-bit key of one frame's sensor noise, from (seed, stream, frame, ...) by numpy's
    SeedSequence hash, so nearby seeds and frames get unrelated keys."""
    return int(np.random.SeedSequence([seed, *stream]).generate_state(1, np.uint64)[0])


# SplitMix64 (Steele, Lea & Flood 2014; the seeder of Java's SplittableRandom and of
# xoshiro): output n of the stream seeded with `key` is mix(key + (n + 1) * golden).
# It passes TestU01's BigCrush as a sequence, and being a function of the counter it needs
# no state: any pixel's number can be computed on any thread in any order.
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_LOW32 = np.uint64(0xFFFFFFFF)

# Gaussian from a uniform by the inverse normal CDF (P. J. Acklam's rational approximation,
# relative error < 1.15e-9; tests check it against scipy.special.ndtri). Chosen over
# Box-Muller because the central branch (95 % of pixels) is a division of two polynomials,
# which LLVM vectorises: measured 2.4 ms per 640x480 pair on one core, vs 11 ms for
# Box-Muller (log, sqrt, cos, sin per pair) and 7.7 ms for numpy's standard_normal.
_ACK_A = (-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02,
          1.383577518672690e02, -3.066479806614716e01, 2.506628277459239e00)
_ACK_B = (-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02,
          6.680131188771972e01, -1.328068155288572e01)
_ACK_C = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00,
          -2.549732539343734e00, 4.374664141464968e00, 2.938163982698783e00)
_ACK_D = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00,
          3.754408661907416e00)
_ACK_P_LOW = 0.02425


@njit(cache=True, inline="always")
def _splitmix64(key, n):
    z = key + (n + np.uint64(1)) * _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


@njit(cache=True, inline="always")
def _ndtri_central(p):
    a, b = _ACK_A, _ACK_B
    q = p - 0.5
    r = q * q
    num = (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q
    return num / (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0)


@njit(cache=True)  # not inlined: keeps its log out of the vectorised central loop
def _ndtri_lower_tail(p):
    c, d = _ACK_C, _ACK_D
    q = math.sqrt(-2.0 * math.log(p))
    num = ((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]
    return num / ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0)


@njit(cache=True)
def _ndtri(p):
    """Inverse standard normal CDF for p in (0, 1) (scalar; the kernels use the parts)."""
    if p < _ACK_P_LOW:
        return _ndtri_lower_tail(p)
    if p > 1.0 - _ACK_P_LOW:
        return -_ndtri_lower_tail(1.0 - p)
    return _ndtri_central(p)


@njit(cache=True, inline="always")
def _row_normals(key, first, u, out):
    """N(0, 1) of one image row into `out`: pixels (2j, 2j + 1) are the high and low 32
    bits of output `first + j` of the key's stream, each a uniform (k + 0.5) / 2^32 (never
    0 or 1; symmetric, so the tails stop at +-6.3 sigma) through the inverse normal CDF.
    `u` is scratch of the row's length."""
    width = u.shape[0]
    for j in range((width + 1) // 2):
        z = _splitmix64(key, first + np.uint64(j))
        u[2 * j] = (np.float64(np.int64(z >> np.uint64(32))) + 0.5) * 2.0**-32
        if 2 * j + 1 < width:
            u[2 * j + 1] = (np.float64(np.int64(z & _LOW32)) + 0.5) * 2.0**-32
    for c in range(width):
        out[c] = _ndtri_central(u[c])
    for c in range(width):  # ~5 % of pixels: a second pass, so the first one vectorises
        p = u[c]
        if p < _ACK_P_LOW:
            out[c] = _ndtri_lower_tail(p)
        elif p > 1.0 - _ACK_P_LOW:
            out[c] = -_ndtri_lower_tail(1.0 - p)


@njit(cache=True, error_model="numpy", parallel=True)
def _normals_kernel(key, n_cam, height, width):
    """(n_cam, height, width) float64 N(0, 1): row r of camera k starts at output
    (k * height + r) * ceil(width / 2) of the key's stream (rows in parallel)."""
    out = np.empty((n_cam, height, width))
    pairs = np.uint64((width + 1) // 2)
    for i in prange(n_cam * height):
        u = np.empty(width)
        _row_normals(key, np.uint64(i) * pairs, u, out[i // height, i % height])
    return out


@njit(cache=True, error_model="numpy", parallel=True, nogil=True)
def _sensor_kernel(left, right, sigma, key):
    """uint8 (2, h, w): clip(rint(image + sigma * N(0, 1)), 0, 255), rows in parallel.

    The normal of pixel (k, r, c) is `_normals_kernel`'s there; the sum is float32 like
    numpy's `img + np.float32(sigma) * np.float32(normals)`. Each row is computed by the
    same code from its own counters, so the bytes do not depend on the threads or chunks.
    """
    height, width = left.shape
    out = np.empty((2, height, width), np.uint8)
    pairs = np.uint64((width + 1) // 2)
    s32 = np.float32(sigma)
    lo, hi = np.float32(0.0), np.float32(255.0)
    for i in prange(2 * height):
        k = i // height
        r = i % height
        img = left[r] if k == 0 else right[r]
        u = np.empty(width)
        g = np.zeros(width)
        if sigma > 0.0:
            _row_normals(key, np.uint64(i) * pairs, u, g)
        for c in range(width):
            v = img[c] + s32 * np.float32(g[c])
            out[k, r, c] = np.uint8(min(max(np.rint(v), lo), hi))
    return out


def sensor_normals(key: int, n_cam: int, height: int, width: int) -> np.ndarray:
    """The float64 N(0, 1) field `finish_pair` adds, times sigma, for `key` (tests)."""
    return _normals_kernel(np.uint64(key), n_cam, height, width)


def render_stereo(
    scene: Scene, pose_wc: np.ndarray, cam: StereoCamera, noise_sigma: float, key: int,
) -> tuple[np.ndarray, np.ndarray]:
    """uint8 (left, right) images; the right camera is baseline_m along the left x axis.

    `key` (see `noise_key`) fixes the sensor noise."""
    return finish_pair(*render_pair(scene, pose_wc, cam), noise_sigma, key)


def render_pair(
    scene: Scene, pose_wc: np.ndarray, cam: StereoCamera
) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free float32 (left, right): the ray-casting part of `render_stereo`."""
    right = pose_wc.copy()
    right[:3, 3] = pose_wc[:3, 3] + cam.baseline_m * pose_wc[:3, 0]
    return render_view(scene, pose_wc, cam), render_view(scene, right, cam)


def finish_pair(
    left: np.ndarray, right: np.ndarray, noise_sigma: float, key: int
) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian sensor noise of sigma `noise_sigma` grey levels and 8-bit quantisation.

    Every pixel's noise is a function of (key, camera, row, column) (counter-based
    SplitMix64, inverse normal CDF), so it runs on every core and the result does not
    depend on the thread count, on the chunking or on which thread runs it.
    """
    if left.shape != right.shape:
        raise ValueError(f"left {left.shape} and right {right.shape} images differ in shape")
    both = _sensor_kernel(np.ascontiguousarray(left, np.float32),
                          np.ascontiguousarray(right, np.float32), float(noise_sigma),
                          np.uint64(key))
    return both[0], both[1]
