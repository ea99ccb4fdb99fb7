"""The compiled NMS and descriptor sampling equal their plain OpenCV / numpy constructions.

features.nms and features.describe are speed rewrites (issue 23): the references here
are the constructions they replaced, written out with OpenCV dilate/erode/compare/
findNonZero and numpy fancy indexing, on random responses (many plateaus and ties at
small value ranges) and on a real KITTI image's filter responses.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from geovo.vo import features


def _nms_reference(f1, f2, n, threshold, margin):
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * n + 1, 2 * n + 1))
    us, vs, cs = [], [], []
    for cls, (f, is_max) in enumerate(((f1, True), (f1, False), (f2, True), (f2, False))):
        if is_max:
            mask = (f == cv2.dilate(f, kernel)) & (f > threshold)
        else:
            mask = (f == cv2.erode(f, kernel)) & (f < -threshold)
        mask[:margin] = False
        mask[-margin:] = False
        mask[:, :margin] = False
        mask[:, -margin:] = False
        v, u = np.nonzero(mask)  # row-major, like findNonZero
        us.append(u)
        vs.append(v)
        cs.append(np.full(u.size, cls))
    return np.concatenate(us), np.concatenate(vs), np.concatenate(cs)


@pytest.mark.parametrize("value_range", [3, 60, 2000])
@pytest.mark.parametrize(("n", "threshold", "margin"), [(3, 50, 4), (1, 0, 1), (5, 10, 9)])
def test_nms_equals_opencv_construction(value_range, n, threshold, margin):
    rng = np.random.default_rng(value_range * 100 + n)
    shape = (61, 97)
    f1 = rng.integers(-value_range, value_range + 1, shape).astype(np.int16)
    f2 = rng.integers(-value_range, value_range + 1, shape).astype(np.int16)
    got = features.nms(f1, f2, n, threshold, margin)
    ref = _nms_reference(f1, f2, n, threshold, margin)
    for g, r in zip(got, ref, strict=True):
        assert g.dtype == np.int32
        np.testing.assert_array_equal(g, r)


def test_nms_and_describe_on_a_real_image(kitti06):
    from geovo.io.datasets import open_sequence

    img = open_sequence(kitti06).load_pair(0)[0]
    blob, corner = features.filter_responses(img)
    got = features.nms(blob, corner, 3, 50, 8)
    ref = _nms_reference(blob, corner, 3, 50, 8)
    assert got[0].size > 1000  # a textured street: thousands of extrema
    for g, r in zip(got, ref, strict=True):
        np.testing.assert_array_equal(g, r)
    du, dv = features.gradients(img, 0.0625)
    u, v = got[0], got[1]
    desc = features.describe(du, dv, u, v, features.PATTERN)
    py, px = features.PATTERN[:, 1], features.PATTERN[:, 0]
    ref_desc = np.hstack([du[v[:, None] + py, u[:, None] + px],
                          dv[v[:, None] + py, u[:, None] + px]]).astype(np.int16)
    np.testing.assert_array_equal(desc, ref_desc)


def test_nms_without_extrema_is_empty():
    flat = np.zeros((20, 20), np.int16)
    u, v, cls = features.nms(flat, flat, 2, 5, 3)
    assert u.size == v.size == cls.size == 0
