"""Outlier removal (Delaunay neighbour consistency) and bucketing on hand-made matches."""

from __future__ import annotations

import numpy as np

from geovo.vo import matching
from geovo.vo.config import MatcherConfig


def _consistent(n=60, seed=0):
    """Matches of a fronto-parallel scene: same disparity (10 px) and flow (3 px) everywhere."""
    rng = np.random.default_rng(seed)
    pos = np.zeros((n, 8))
    pos[:, :2] = rng.choice(np.arange(10, 600), (n, 2), replace=False)
    pos[:, 2] = pos[:, 0] - 10.0
    pos[:, 3] = pos[:, 1]
    pos[:, 4:] = pos[:, :4] + [3.0, 0.0, 3.0, 0.0]
    return pos


def test_a_match_with_foreign_flow_is_removed_and_the_rest_kept():
    pos = _consistent()
    cfg = MatcherConfig()
    pos[7, 4] += 4 * cfg.outlier_flow_tolerance_px  # left flow disagrees with every neighbour
    pos[11, 2] -= 4 * cfg.outlier_disp_tolerance_px  # disparity at t-1 disagrees
    keep = matching.remove_outliers(pos, cfg)
    assert not keep[7] and not keep[11]
    assert keep.sum() == len(pos) - 2


def test_degenerate_layouts_keep_everything():
    cfg = MatcherConfig()
    line = _consistent(10)
    line[:, 1] = line[:, 3] = 50.0  # all on one row: no triangle, nothing to compare
    line[:, 5] = line[:, 7] = 50.0
    assert matching.remove_outliers(line, cfg).all()
    same = np.repeat(line[:1], 5, axis=0)  # all at one pixel
    assert matching.remove_outliers(same, cfg).all()
    assert matching.remove_outliers(line[:3], cfg).all()  # fewer than 4 matches


def test_bucketing_keeps_the_cheapest_per_cell():
    cfg = MatcherConfig()
    w, h = cfg.bucket_width_px, cfg.bucket_height_px
    pos = np.zeros((7, 8))
    pos[:, 0] = [1, 2, 3, 4, w + 1, w + 2, 5]
    pos[:, 1] = [1, 2, 3, 4, 1, 2, h + 1]
    cost = np.array([40, 10, 30, 20, 5, 6, 1])
    sel = matching.bucket(pos, cost, cfg)
    # cell (0,0) holds 0-3: the two cheapest are 1 (10) and 3 (20); cells (1,0), (0,1) keep all
    np.testing.assert_array_equal(sel, [1, 3, 4, 5, 6])


def _band_limited_pair(shift_u: float, shift_v: float, seed: int = 3):
    """A periodic band-limited random texture and a copy moved by an exact sub-pixel shift.

    Periodic (filtered in the Fourier domain), so the Fourier shift is exact everywhere,
    not only away from the borders.
    """
    rng = np.random.default_rng(seed)
    k_v = np.fft.fftfreq(240)[:, None]
    k_u = np.fft.fftfreq(320)[None, :]
    spec = np.fft.fft2(rng.normal(0.0, 1.0, (240, 320))) * np.exp(
        -2 * (np.pi * 0.8) ** 2 * (k_u**2 + k_v**2))  # Gaussian blur sigma 0.8 px
    img = np.real(np.fft.ifft2(spec))
    img = 128.0 + 35.0 * img / img.std()
    moved = np.real(np.fft.ifft2(np.fft.fft2(img) * np.exp(-2j * np.pi * (k_u * shift_u
                                                                            + k_v * shift_v))))
    q = lambda a: np.clip(np.rint(a), 0, 255).astype(np.uint8)  # noqa: E731
    return q(img), q(moved)


def _refined_shift(method: str, shift_u: float, shift_v: float) -> np.ndarray:
    from geovo.vo.config import DetectorConfig
    from geovo.vo.features import detect

    a, b = _band_limited_pair(shift_u, shift_v)
    fa, fb = detect(a, DetectorConfig()), detect(b, DetectorConfig())
    inner = (fa.u_px > 30) & (fa.u_px < 290) & (fa.v_px > 30) & (fa.v_px < 210)
    uv = np.column_stack([fa.u_px[inner], fa.v_px[inner]]).astype(float)
    pos = np.tile(uv, (1, 4))  # every target starts at the reference's whole pixel
    out = matching.refine(pos, fa, fb, fb, fb, MatcherConfig(subpixel_method=method))
    return out[:, 4:6] - uv


def test_lk_refinement_has_no_pixel_locking_and_scatters_less_than_the_parabola():
    """Sub-pixel refinement of an exactly known shift of a band-limited image.

    The parabola through the SSD at -1/0/+1 px pulls estimates towards the whole pixel
    (pixel locking: here -0.01 to -0.035 px at 0.1-0.4 px shifts), so slow motion comes
    out short. Lucas-Kanade with Lanczos-4 resampling has no such pull: bound 0.005 px
    on the mean, the kernel's worst phase error over 0.5-2 rad/px (0.004 px; bilinear or
    cubic samples would be off by ~0.015 px at 1 rad/px); the mean's own sampling error
    is ~0.0003 px (0.01 px spread, ~1000 features). Its spread is smaller too: at most
    3/4 of the parabola's (~1/5 at 0.1 px, ~1/2 at 0.4 px here).
    """
    for s in (0.1, 0.25, 0.4):
        for su, sv in ((s, 0.0), (0.0, s)):
            lk = _refined_shift("lk", su, sv)
            par = _refined_shift("parabola", su, sv)
            axis = 0 if su else 1
            assert abs(lk[:, axis].mean() - s) < 0.005, (s, lk.mean(axis=0))
            assert abs(lk[:, 1 - axis].mean()) < 0.005
            assert par[:, axis].mean() - s < -0.005  # the locking lk removes
            assert lk[:, axis].std() < 0.75 * par[:, axis].std(), (s, lk.std(0), par.std(0))


def test_lk_refinement_keeps_a_whole_pixel_match_and_falls_back_on_flat_patches():
    from geovo.vo.config import DetectorConfig
    from geovo.vo.features import detect

    a, _ = _band_limited_pair(0.0, 0.0)
    fa = detect(a, DetectorConfig())
    inner = (fa.u_px > 30) & (fa.u_px < 290) & (fa.v_px > 30) & (fa.v_px < 210)
    pos = np.tile(np.column_stack([fa.u_px[inner], fa.v_px[inner]]).astype(float), (1, 4))
    same = matching.refine(pos, fa, fa, fa, fa, MatcherConfig(subpixel_method="lk"))
    assert np.abs(same - pos).max() < 0.01  # the image itself: stays at the whole pixel

    flat = np.full((240, 320), 128, np.uint8)
    f = detect(a, DetectorConfig())
    g = detect(flat, DetectorConfig())
    pos = np.array([[100.0, 100.0] * 4])
    out = matching.refine(pos, g, g, g, g, MatcherConfig(subpixel_method="lk"))
    assert np.array_equal(out, pos)  # no texture: no movement, no NaN
    out = matching.refine(pos, f, g, g, g, MatcherConfig(subpixel_method="lk"))
    assert np.all(np.isfinite(out)) and np.abs(out - pos).max() <= 1.0


def _features(u, v, cls):
    from geovo.vo.features import Features

    n = len(u)
    desc = np.arange(n * 32, dtype=np.int16).reshape(n, 32)  # row i tells which feature it is
    img = np.zeros((40, 64), np.uint8)
    return Features(np.asarray(u, np.int32), np.asarray(v, np.int32), np.asarray(cls, np.int32),
                    desc, img, img)


def test_bin_features_orders_by_class_row_column_whatever_the_input_order():
    # Independent construction: the bin of a feature is (class, v // row_bin, u // 16); a
    # search visits a bin row as one span, so features must be sorted by (bin, u) and
    # starts[b] is the number of features in bins before b.
    rng = np.random.default_rng(3)
    for row_bin in (1, 2, 3):
        cells = rng.choice(40 * 64 * 4, 300, replace=False)
        cls, rest = np.divmod(cells, 40 * 64)
        v, u = np.divmod(rest, 64)
        n_rows, n_cols = -(-40 // row_bin), -(-64 // matching.COL_BIN_PX)
        key = (cls * n_rows + v // row_bin) * n_cols + u // matching.COL_BIN_PX
        want_starts = np.r_[0, np.cumsum(np.bincount(key, minlength=4 * n_rows * n_cols))]
        row_major = np.lexsort((u, v, cls))  # the order detect() returns
        for order in (rng.permutation(300), row_major):
            f = _features(u[order], v[order], cls[order])
            b = matching.bin_features(f, 40, 64, row_bin)
            # stable: features of one bin at one column (row_bin > 1) keep their input order
            want = order[np.lexsort((u[order], key[order]))]
            np.testing.assert_array_equal(b.feats.u_px, u[want])
            np.testing.assert_array_equal(b.feats.v_px, v[want])
            np.testing.assert_array_equal(b.feats.cls, cls[want])
            # each descriptor moved with its feature
            np.testing.assert_array_equal(order[b.feats.desc[:, 0] // 32], want)
            np.testing.assert_array_equal(b.starts, want_starts)


def test_lanczos_taps_are_the_kernel_at_whole_pixel_offsets():
    # reference: sinc(x) sinc(x / 4) from numpy's sinc at each tap, normalised to unit sum;
    # the helper gets its sines by symmetry (sign flips and a rotation), so the weights
    # agree to rounding: a few ulps of 1.0
    wts = np.empty(8)
    for frac in np.r_[0.0, 1e-13, 0.25, 0.5, 0.999999, np.random.default_rng(3).random(200)]:
        x = frac - (np.arange(8) - 3)
        ref = np.sinc(x) * np.sinc(x / 4)
        matching._lanczos_taps(frac, wts)
        np.testing.assert_allclose(wts, ref / ref.sum(), rtol=0, atol=4e-15)
    matching._lanczos_taps(0.0, wts)
    assert wts[3] == 1.0 and np.count_nonzero(wts) == 1  # a whole pixel samples itself
