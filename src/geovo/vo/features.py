"""Feature detection and description of the libviso2-style front end (METHOD §6.1-2).

Two 5x5 filter responses per image, a blob filter (centre 8, inner ring +1,
outer ring -1) and a checkerboard/corner filter, are computed with OpenCV box
and separable filters (cheaper than a generic 5x5 filter2D, same values).
Non-maximum suppression in (2n+1)^2 windows keeps maxima above +threshold and
minima below -threshold of both (a plateau of equal values may yield adjacent
twins; matching keeps at most one per cycle), giving four classes that only match within
their class. A feature is described by 5x5 Sobel du/dv responses (saturated to
uint8 around 128) sampled at 16 fixed sparse offsets: 32 values compared by SAD
(stored as int16 so the compiled SAD loop vectorises).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit, uint64

from geovo.vo.config import DetectorConfig

# (dx, dy) offsets of the descriptor pattern, inside an 11x11 window.
PATTERN = np.array(
    [
        (-5, -1), (-5, 1), (5, -1), (5, 1), (-1, -5), (1, -5), (-1, 5), (1, 5),
        (-3, -3), (3, -3), (-3, 3), (3, 3), (-1, -1), (1, -1), (-1, 1), (1, 1),
    ],
    dtype=np.int32,
)
PATTERN_RADIUS_PX = 5
DESCRIPTOR_BYTES = 2 * PATTERN.shape[0]
N_CLASSES = 4  # blob max, blob min, corner max, corner min

_CORNER_1D = np.array([-1, -1, 0, 1, 1], dtype=np.float32)


@dataclass(frozen=True)
class Features:
    """Detected features of one image plus the gradient images needed for refinement."""

    u_px: np.ndarray  # int32 (N,)
    v_px: np.ndarray  # int32 (N,)
    cls: np.ndarray  # int32 (N,) 0..3
    desc: np.ndarray  # int16 (N, 32): uint8 gradient values widened for fast SAD
    du: np.ndarray  # uint8 (H, W) Sobel x, 128 = zero
    dv: np.ndarray  # uint8 (H, W) Sobel y

    def __len__(self) -> int:
        return int(self.u_px.shape[0])


@njit(cache=True, nogil=True)
def _blob(img, box3, box5):
    """Blob response 2*box3 - box5 + 7*centre == the 5x5 blob mask."""
    h, w = img.shape
    out = np.empty((h, w), np.int16)
    for y in range(h):
        for x in range(w):
            out[y, x] = 2 * box3[y, x] - box5[y, x] + 7 * np.int16(img[y, x])
    return out


def filter_responses(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(blob, corner) int16 5x5 filter responses of a uint8 image."""
    box3 = cv2.boxFilter(img, cv2.CV_16S, (3, 3), normalize=False)
    box5 = cv2.boxFilter(img, cv2.CV_16S, (5, 5), normalize=False)
    blob = _blob(img, box3, box5)
    # -a (x) a with a = [-1,-1,0,1,1]: top-left block -1, like libviso2's checkerboard.
    corner = cv2.sepFilter2D(img, cv2.CV_16S, _CORNER_1D, -_CORNER_1D)
    return blob, corner


@njit(cache=True, nogil=True)
def _extremum_flags(f1, d1, e1, f2, d2, e2, threshold, margin):
    """uint8 image of class bits (1 blob max, 2 blob min, 4 corner max, 8 corner min) of the
    pixels inside the margin that equal their window's max (d) / min (e) beyond +-threshold.

    Unsigned indices: without a wrap-around test per read the loop vectorises (~10x)."""
    h, w = f1.shape
    flags = np.zeros((h, w), np.uint8)
    for yy in range(margin, h - margin):
        y = uint64(yy)
        for xx in range(margin, w - margin):
            x = uint64(xx)
            a = f1[y, x]
            b = f2[y, x]
            flags[y, x] = (np.uint8((a > threshold) & (a == d1[y, x]))
                           | np.uint8(((a < -threshold) & (a == e1[y, x])) << 1)
                           | np.uint8(((b > threshold) & (b == d2[y, x])) << 2)
                           | np.uint8(((b < -threshold) & (b == e2[y, x])) << 3))
    return flags


@njit(cache=True, nogil=True)
def _collect(flags, margin):
    """(u, v, cls) int32 of the flagged pixels, class by class, row-major within a class.

    A count pass (no branches: it vectorises), then one fill pass; about 40 % of
    findNonZero plus a split of its points by class."""
    h, w = flags.shape
    c0 = c1 = c2 = c3 = 0
    for y in range(margin, h - margin):
        row = flags[y]
        for x in range(margin, w - margin):
            m = np.int64(row[uint64(x)])
            c0 += m & 1
            c1 += (m >> 1) & 1
            c2 += (m >> 2) & 1
            c3 += (m >> 3) & 1
    total = c0 + c1 + c2 + c3
    u = np.empty(total, np.int32)
    v = np.empty(total, np.int32)
    cls = np.empty(total, np.int32)
    fill = np.array([0, c0, c0 + c1, c0 + c1 + c2])  # next slot of each class
    for y in range(margin, h - margin):
        row = flags[y]
        for x in range(margin, w - margin):
            m = row[uint64(x)]
            if m == 0:
                continue
            for c in range(N_CLASSES):
                if (m >> c) & 1:
                    p = uint64(fill[c])
                    u[p], v[p], cls[p] = x, y, c
                    fill[c] += 1
    return u, v, cls


def nms(
    f1: np.ndarray, f2: np.ndarray, n: int, threshold: int, margin: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Non-maximum suppression of two responses into four classes.

    A pixel is a feature of class 0/1 (blob max/min) or 2/3 (corner max/min)
    when it equals the max (min) of its (2n+1)^2 window and beats +threshold
    (-threshold), and lies at least `margin` px inside the image. The window max/min come
    from OpenCV dilate/erode, the tests and the collection by class from compiled passes
    (a third of the time of OpenCV compares and a findNonZero per class, same features). Returns
    (u, v, cls) int32, class by class, row-major within a class.
    """
    h, w = f1.shape
    if margin <= 0 or 2 * margin >= min(h, w):
        # the reference construction zeroed mask[-margin:], i.e. everything, at margin 0
        empty = np.zeros(0, np.int32)
        return empty, empty.copy(), empty.copy()
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * n + 1, 2 * n + 1))
    flags = _extremum_flags(f1, cv2.dilate(f1, kernel), cv2.erode(f1, kernel),
                            f2, cv2.dilate(f2, kernel), cv2.erode(f2, kernel), int(threshold),
                            int(margin))
    return _collect(flags, int(margin))


@njit(cache=True, nogil=True)
def describe(du, dv, u, v, pattern):
    """(N, 32) int16 descriptors: du then dv sampled at the pattern around each feature."""
    n = u.shape[0]
    m = pattern.shape[0]
    w = du.shape[1]
    fu = du.ravel()
    fv = dv.ravel()
    off = np.empty(m, np.int64)  # the pattern as offsets in the flattened image
    for k in range(m):
        off[k] = pattern[k, 1] * w + pattern[k, 0]
    out = np.empty((n, 2 * m), np.int16)
    for i in range(n):
        base = v[i] * w + u[i]
        ui = uint64(i)
        for k in range(m):
            # unsigned indices: no negative-index wrap-around test per read or write
            q = uint64(base + off[k])
            out[ui, uint64(k)] = fu[q]
            out[ui, uint64(m + k)] = fv[q]
    return out


def gradients(img: np.ndarray, sobel_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """5x5 Sobel du, dv saturated to uint8 with 128 meaning zero gradient."""
    du = cv2.Sobel(img, cv2.CV_8U, 1, 0, ksize=5, scale=sobel_scale, delta=128)
    dv = cv2.Sobel(img, cv2.CV_8U, 0, 1, ksize=5, scale=sobel_scale, delta=128)
    return du, dv


def detect(img: np.ndarray, cfg: DetectorConfig) -> Features:
    """Features (four classes) with descriptors of one rectified uint8 image.

    With cfg.half_resolution the filters and NMS run on the 2x2-averaged image
    (as libviso2 does by default: 4x fewer pixels, fewer but stronger
    features); positions are doubled and described/refined at full resolution.
    """
    img = np.ascontiguousarray(img, dtype=np.uint8)
    margin = max(cfg.margin_px, PATTERN_RADIUS_PX + 2)
    if cfg.half_resolution:
        h, w = img.shape
        small = cv2.resize(img[: h - h % 2, : w - w % 2], (w // 2, h // 2),
                           interpolation=cv2.INTER_AREA)
        blob, corner = filter_responses(small)
        u, v, cls = nms(blob, corner, cfg.nms_n, cfg.nms_threshold, (margin + 1) // 2)
        u *= 2
        v *= 2
    else:
        blob, corner = filter_responses(img)
        u, v, cls = nms(blob, corner, cfg.nms_n, cfg.nms_threshold, margin)
    du, dv = gradients(img, cfg.sobel_scale)
    desc = describe(du, dv, u, v, PATTERN)
    return Features(u, v, cls, desc, du, dv)
