"""Sensor noise: counter-based SplitMix64 + inverse normal CDF, checked against references
and against the sampling distribution of its statistics."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special, stats

from geovo.sim.render import (
    _ndtri,
    _splitmix64,
    finish_pair,
    noise_key,
    render_threads,
    sensor_normals,
)

H, W = 480, 640
N = 2 * H * W  # normals in one stereo frame
# Tolerances on statistics of N i.i.d. N(0, 1): 5 standard errors of the sampling
# distribution (a false alarm has probability ~6e-7 per check): mean SE 1/sqrt(N), sample
# variance SE sqrt(2 / N), a correlation coefficient of n independent pairs SE 1/sqrt(n).
Z = 5.0


def _reference_normals(key: int, n_cam: int, height: int, width: int) -> np.ndarray:
    """The documented layout, re-implemented in numpy + scipy: pixel pair (2j, 2j + 1) of row
    r of camera k = high, low 32 bits of SplitMix64 output (k * height + r) * ceil(w/2) + j."""
    pairs = (width + 1) // 2
    n = np.arange(n_cam * height * pairs, dtype=np.uint64)
    with np.errstate(over="ignore"):
        z = np.uint64(key) + (n + np.uint64(1)) * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    hi = (z >> np.uint64(32)).astype(np.float64)
    lo = (z & np.uint64(0xFFFFFFFF)).astype(np.float64)
    u = np.stack([hi, lo], axis=-1).reshape(n_cam, height, 2 * pairs)[..., :width]
    return special.ndtri((u + 0.5) * 2.0**-32)


def test_splitmix64_reference_values():
    # published SplitMix64 outputs (Steele et al.; Vigna's splitmix64.c): seed 0 and the
    # widely quoted sequence for seed 1234567
    assert int(_splitmix64(np.uint64(0), np.uint64(0))) == 0xE220A8397B1DCDAF
    assert int(_splitmix64(np.uint64(0), np.uint64(1))) == 0x6E789E6AA1B965F4
    want = [6457827717110365317, 3203168211198807973, 9817491932198370423,
            4593380528125082431, 16408922859458223821]
    assert [int(_splitmix64(np.uint64(1234567), np.uint64(n))) for n in range(5)] == want


def test_inverse_cdf_matches_scipy():
    """Acklam's approximation: relative error <= 1.15e-9 (his stated bound) vs scipy's ndtri,
    over the centre, both branch points and both tails down to the 2^-33 the kernel uses."""
    p = np.concatenate([
        np.linspace(2.0**-33, 1 - 2.0**-33, 20001),
        np.geomspace(2.0**-33, 0.05, 2000), 1.0 - np.geomspace(2.0**-33, 0.05, 2000),
        [0.02425, 0.02425 * (1 - 1e-12), 0.97575, 0.5],
    ])
    got = np.array([_ndtri(x) for x in p])
    want = special.ndtri(p)
    assert np.all(np.abs(got - want) <= 1.15e-9 * np.abs(want) + 1e-15)


def test_kernel_follows_the_documented_layout():
    key = noise_key(7, 9, 3)
    got = sensor_normals(key, 2, 6, 9)  # odd width: the last pair keeps its high half only
    want = _reference_normals(key, 2, 6, 9)
    assert np.all(np.abs(got - want) <= 1.15e-9 * np.abs(want) + 1e-15)
    # a 640-wide row: same layout (the vectorised central loop and the tail pass)
    got = sensor_normals(key, 2, 3, W)
    want = _reference_normals(key, 2, 3, W)
    assert np.all(np.abs(got - want) <= 1.15e-9 * np.abs(want) + 1e-15)


@pytest.fixture(scope="module")
def frames():
    """Normals of three consecutive frames of a drive (as `simulate drive` keys them)."""
    return [sensor_normals(noise_key(0, 9, i), 2, H, W) for i in (10, 11, 12)]


def test_mean_variance_and_shape(frames):
    x = frames[0].ravel()
    assert abs(x.mean()) < Z / np.sqrt(N)
    assert abs(x.var() - 1.0) < Z * np.sqrt(2.0 / N)
    # the whole distribution: Kolmogorov-Smirnov vs N(0, 1); a p-value below 1e-4 would
    # mean a visibly wrong shape (the key is fixed, so the test is deterministic)
    assert stats.kstest(x, "norm").pvalue > 1e-4
    # tails: P(|x| > 3) = 0.0027; the count is binomial, 5 sigma
    p3 = 2 * special.ndtr(-3.0)
    n3 = np.count_nonzero(np.abs(x) > 3.0)
    assert abs(n3 - N * p3) < Z * np.sqrt(N * p3 * (1 - p3))
    assert np.abs(x).max() < 6.4  # (k + 0.5) / 2^32 never reaches 0 or 1: cut at 6.3 sigma


def _corr_ok(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = a.ravel(), b.ravel()
    return abs(np.corrcoef(a, b)[0, 1]) < Z / np.sqrt(a.size)


def test_no_correlation_between_neighbours_cameras_and_frames(frames):
    f0, f1, f2 = frames
    left, right = f0[0], f0[1]
    assert _corr_ok(left[:, 0::2], left[:, 1::2])  # the two halves of one 64-bit output
    assert _corr_ok(left[:, 0::2] ** 2, left[:, 1::2] ** 2)  # ... not even in magnitude
    assert _corr_ok(left[:, 1:-1:2], left[:, 2::2])  # neighbours from consecutive outputs
    assert _corr_ok(left[:-1], left[1:])  # vertical neighbours
    assert _corr_ok(left, right)  # same pixel, left vs right camera
    assert _corr_ok(f0, f1) and _corr_ok(f1, f2)  # same pixel, consecutive frames
    assert _corr_ok(f0[:, :, :-1], f1[:, :, 1:])  # and shifted by one pixel


def test_keys_differ_for_frames_streams_and_seeds():
    keys = {noise_key(s, st, i) for s in (0, 1) for st in (9, 10) for i in range(50)}
    assert len(keys) == 200
    assert all(0 <= k < 2**64 for k in keys)


def test_finish_pair_is_numpy_noise_plus_rounding():
    """Same bytes as numpy's clip(rint(img + sigma * normals)) in float32, including values
    outside 0..255 and exact .5 (rint rounds half to even)."""
    rng = np.random.default_rng(5)
    img = rng.uniform(-20.0, 275.0, (2, 40, 33)).astype(np.float32)
    img[0, 0, :6] = [0.5, 1.5, 2.5, 254.5, -0.5, 255.5]
    key = noise_key(3, 9, 1)
    for sigma in (0.0, 1.0, 7.5):
        left8, right8 = finish_pair(img[0], img[1], sigma, key)
        g = sensor_normals(key, 2, 40, 33).astype(np.float32)
        want = np.clip(np.rint(img + np.float32(sigma) * g), 0, 255).astype(np.uint8)
        assert left8.dtype == np.uint8 and left8.shape == (40, 33)
        assert np.array_equal(left8, want[0]) and np.array_equal(right8, want[1])


def test_finish_pair_same_bytes_on_any_thread_count():
    img = np.random.default_rng(2).uniform(0, 255, (2, H, W)).astype(np.float32)
    key = noise_key(0, 9, 4)
    outs = []
    for n in (1, None):
        with render_threads(n):
            outs.append(finish_pair(img[0], img[1], 2.0, key))
    assert all(np.array_equal(a, b) for a, b in zip(outs[0], outs[1], strict=True))


def test_finish_pair_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="differ in shape"):
        finish_pair(np.zeros((4, 5), np.float32), np.zeros((4, 6), np.float32), 1.0, 1)
