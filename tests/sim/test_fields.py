"""Rain, drying, affinity, footprint and scalar-map fields against what they claim (model.md 4.1,
4.2, 4.9, 4.11). Each statistical test uses a fixed seed and a band wide enough to hold for any
seed but narrow enough to reject the obvious mistakes (a doubled rate, a wrong distribution)."""

from __future__ import annotations

import math

import imageio.v3 as iio
import numpy as np
import pytest
from scipy import stats

from pipeline.io.images import write_exr
from pipeline.sim.fields import (
    bump_affinity,
    combine_affinity,
    dry_in_place,
    drying_factor,
    footprint_bumpiness,
    image_affinity,
    noise_affinity,
    rain_arrivals,
)
from pipeline.sim.sampling import sample_scalar
from pipeline.sim.surface import tangent_normals

# --- rain ------------------------------------------------------------------------------------

RATE, W, H, DURATION, RADII = 200.0, 0.5, 0.5, 400.0, (0.5e-3, 2.0e-3)


def poisson_z(count: int, mu: float) -> float:
    return abs(count - mu) / math.sqrt(mu)


@pytest.fixture(scope="module")
def rain():
    return rain_arrivals(np.random.default_rng(20240601), RATE, W, H, DURATION, RADII)


def test_rain_count_matches_the_rate(rain):
    x, y, radius, t = rain
    mu = RATE * W * H * DURATION  # 20000 expected
    assert len(x) == len(y) == len(radius) == len(t)
    assert poisson_z(len(t), mu) < 4
    # A doubled rate gives ~2 mu arrivals; the same test must reject it.
    x2, *_ = rain_arrivals(np.random.default_rng(7), 2 * RATE, W, H, DURATION, RADII)
    assert poisson_z(len(x2), mu) > 4
    assert poisson_z(len(x2), 2 * mu) < 4


def test_rain_per_second_counts_are_poisson(rain):
    _, _, _, t = rain
    counts = np.bincount(np.floor(t).astype(np.int64), minlength=int(DURATION))
    assert len(counts) == int(DURATION)
    mean = RATE * W * H
    assert abs(counts.mean() - mean) < 4 * math.sqrt(mean / DURATION)
    # Dispersion index var / mean ~ 1 for Poisson; (n - 1) D ~ chi^2(n - 1), sd of D ~ sqrt(2/n) = 0.07.
    dispersion = counts.var(ddof=1) / counts.mean()
    assert 0.7 < dispersion < 1.3
    # Arrival times uniform over [0, duration) and sorted.
    assert np.all(np.diff(t) >= 0)
    assert t.min() >= 0 and t.max() < DURATION
    assert stats.kstest(t / DURATION, "uniform").pvalue > 1e-3


def test_rain_positions_are_uniform_on_the_surface(rain):
    x, y, _, _ = rain
    assert x.min() >= 0 and x.max() < W and y.min() >= 0 and y.max() < H
    assert stats.kstest(x / W, "uniform").pvalue > 1e-3
    assert stats.kstest(y / H, "uniform").pvalue > 1e-3
    # x and y independent of each other and of time.
    assert abs(np.corrcoef(x, y)[0, 1]) < 4 / math.sqrt(len(x))
    # A non-uniform sample (squared) is rejected by the same test.
    assert stats.kstest((x / W) ** 2, "uniform").pvalue < 1e-3


def test_rain_radii_are_uniform_in_radius(rain):
    _, _, radius, _ = rain
    lo, hi = RADII
    assert radius.min() >= lo and radius.max() < hi
    assert stats.kstest(radius, "uniform", args=(lo, hi - lo)).pvalue > 1e-3
    # Log-uniform radii over the same range would be rejected.
    assert stats.kstest(radius, "loguniform", args=(lo, hi)).pvalue < 1e-3


def test_rain_is_reproducible_per_seed():
    a = rain_arrivals(np.random.default_rng(3), 50.0, 1.0, 2.0, 10.0, RADII)
    b = rain_arrivals(np.random.default_rng(3), 50.0, 1.0, 2.0, 10.0, RADII)
    c = rain_arrivals(np.random.default_rng(4), 50.0, 1.0, 2.0, 10.0, RADII)
    for p, q in zip(a, b):
        np.testing.assert_array_equal(p, q)
    assert not np.array_equal(a[0][: min(len(a[0]), len(c[0]))], c[0][: min(len(a[0]), len(c[0]))])
    assert all(arr.dtype == np.float64 for arr in a)


def test_rain_edge_cases():
    x, y, r, t = rain_arrivals(np.random.default_rng(0), 0.0, 1.0, 1.0, 10.0, RADII)
    assert len(x) == len(y) == len(r) == len(t) == 0
    _, _, r, _ = rain_arrivals(np.random.default_rng(0), 100.0, 1.0, 1.0, 1.0, (1e-3, 1e-3))
    assert np.all(r == 1e-3)
    with pytest.raises(ValueError):
        rain_arrivals(np.random.default_rng(0), -1.0, 1.0, 1.0, 1.0, RADII)
    with pytest.raises(ValueError):
        rain_arrivals(np.random.default_rng(0), 1.0, 1.0, 1.0, 1.0, (2e-3, 1e-3))


# --- drying ----------------------------------------------------------------------------------


def test_drying_halves_wetness_after_tau_ln2():
    tau = 3.0
    steps = 1000
    dt = tau * math.log(2) / steps
    w64 = np.full((8, 8), 0.8)
    w32 = np.full((8, 8), 0.8, dtype=np.float32)
    for _ in range(steps):
        dry_in_place(w64, dt, tau)
        dry_in_place(w32, dt, tau)
    np.testing.assert_allclose(w64, 0.4, rtol=1e-9)
    assert w32.dtype == np.float32
    np.testing.assert_allclose(w32, 0.4, rtol=1e-5)  # float32 rounds each step once
    assert drying_factor(dt, tau) ** steps == pytest.approx(0.5, rel=1e-9)


def test_infinite_tau_keeps_the_trail_exactly():
    assert drying_factor(1.0, math.inf) == 1.0
    rng = np.random.default_rng(5)
    w = rng.random((16, 16)).astype(np.float32)
    before = w.copy()
    for _ in range(100):
        dry_in_place(w, 0.01, math.inf)
    np.testing.assert_array_equal(w, before)
    with pytest.raises(ValueError):
        drying_factor(0.1, 0.0)


# --- affinity --------------------------------------------------------------------------------


def test_noise_affinity_statistics_and_reproducibility():
    a = noise_affinity((256, 256), 0.1, 4.0, np.random.default_rng(11))
    assert a.shape == (256, 256) and a.dtype == np.float64
    assert a.min() >= 0
    assert a.mean() == pytest.approx(1.0, abs=1e-9)
    assert a.std() == pytest.approx(0.1, rel=1e-6)
    # Smoothed: neighbours correlated (a white field would have ~0 lag-1 correlation).
    lag1 = np.corrcoef(a[:, :-1].ravel(), a[:, 1:].ravel())[0, 1]
    assert lag1 > 0.9
    np.testing.assert_array_equal(a, noise_affinity((256, 256), 0.1, 4.0, np.random.default_rng(11)))
    assert not np.array_equal(a, noise_affinity((256, 256), 0.1, 4.0, np.random.default_rng(12)))
    # Large sigma is clipped at zero, never negative.
    assert noise_affinity((64, 64), 3.0, 0.0, np.random.default_rng(1)).min() == 0.0


def test_noise_affinity_sigma_zero_is_ones():
    np.testing.assert_array_equal(noise_affinity((10, 20), 0.0, 3.0, np.random.default_rng(0)), np.ones((10, 20)))


def test_bump_affinity():
    flat = np.zeros((16, 16, 3))
    flat[..., 2] = 1.0
    np.testing.assert_array_equal(bump_affinity(flat, 0.5), np.ones((16, 16)))
    # Ridges in u whose slope grows with the row: bumpier rows get higher affinity.
    rows, cols = 32, 32
    uu = (np.arange(cols) + 0.5) / cols
    amplitude = np.linspace(0.0, 1e-3, rows)[:, None]
    height = amplitude * np.sin(2 * np.pi * 4 * uu)[None, :]
    normals = tangent_normals(height, (0.1, 0.1))
    a = bump_affinity(normals, 1.0)
    assert a.mean() == pytest.approx(1.0, rel=1e-9)
    row_means = a.mean(axis=1)
    assert np.all(np.diff(row_means) > 0)
    np.testing.assert_array_equal(bump_affinity(normals, 0.0), np.ones((rows, cols)))
    assert bump_affinity(normals, 5.0).min() >= 0.0


def _write_rgb_exr(path, rgb: np.ndarray) -> None:
    write_exr(path, {"RGB": rgb.astype(np.float32)})


def test_image_affinity_uniform_is_exactly_one(tmp_path):
    path = tmp_path / "uniform.exr"
    _write_rgb_exr(path, np.full((5, 7, 3), 0.37))
    np.testing.assert_array_equal(image_affinity(path, (13, 9)), np.ones((13, 9)))
    grey = tmp_path / "uniform.png"
    iio.imwrite(grey, np.full((6, 6), 120, dtype=np.uint8))
    np.testing.assert_array_equal(image_affinity(grey, (4, 4)), np.ones((4, 4)))


def test_image_affinity_left_dark_right_bright(tmp_path):
    rgb = np.zeros((8, 8, 3))
    rgb[:, 4:] = 0.6
    path = tmp_path / "halves.exr"
    _write_rgb_exr(path, rgb)
    a = image_affinity(path, (16, 16))
    assert a.min() == 0.0  # black -> 0
    assert np.all(a[:, :7] < a[:, 9:].min())
    np.testing.assert_allclose(a[:, :6], 0.0)
    np.testing.assert_allclose(a[:, 10:], 2.0)  # the mean (0.3 luminance-scaled) maps to 1
    # Same shape: texel centres coincide, values are the image's own scaled by its mean.
    same = image_affinity(path, (8, 8))
    np.testing.assert_allclose(same[:, :4], 0.0)
    np.testing.assert_allclose(same[:, 4:], 2.0)


def test_image_affinity_row_convention(tmp_path):
    grey = np.full((10, 10), 20, dtype=np.uint8)
    grey[0] = 255  # bright top row = v near 1
    path = tmp_path / "top.png"
    iio.imwrite(path, grey)
    a = image_affinity(path, (10, 10))
    assert np.argmax(a.mean(axis=1)) == 0
    assert sample_scalar(a, 0.5, 0.97) > 2 * sample_scalar(a, 0.5, 0.03)
    assert sample_scalar(a, 0.5, 0.95) == pytest.approx(a[0, 5])


def test_image_affinity_refuses_black(tmp_path):
    path = tmp_path / "black.exr"
    _write_rgb_exr(path, np.zeros((4, 4, 3)))
    with pytest.raises(ValueError):
        image_affinity(path, (4, 4))


def test_combine_affinity_is_the_product():
    rng = np.random.default_rng(2)
    a, b, c = rng.random((3, 5, 6))
    np.testing.assert_array_equal(combine_affinity(a, b, c), a * b * c)
    np.testing.assert_array_equal(combine_affinity(a), a)
    with pytest.raises(ValueError):
        combine_affinity(a, np.ones((6, 5)))


# --- footprint bumpiness ---------------------------------------------------------------------


def test_footprint_bumpiness_flat_is_zero_and_grows_with_slope():
    flat = np.zeros((32, 32, 3))
    flat[..., 2] = 1.0
    assert footprint_bumpiness(flat, 0.4, 0.6, 0.05, 0.05, 8) == 0.0
    size = (0.1, 0.1)
    uu = (np.arange(64) + 0.5) / 64
    values = []
    for amp in (1e-5, 1e-4, 4e-4, 1e-3):
        height = np.broadcast_to(amp * np.sin(2 * np.pi * 8 * uu)[None, :], (64, 64))
        normals = tangent_normals(np.ascontiguousarray(height), size)
        values.append(footprint_bumpiness(normals, 0.5, 0.5, 1 / 16, 1 / 16, 12))
    assert values[0] > 0
    assert all(b > a for a, b in zip(values, values[1:]))
    # Small slopes: deviation scales ~ linearly with the amplitude.
    assert values[1] / values[0] == pytest.approx(10.0, rel=0.05)
    # The ring is a ring, not a line: ridges running across v (slopes along v) count the same.
    height = np.ascontiguousarray(np.broadcast_to(4e-4 * np.sin(2 * np.pi * 8 * uu)[::-1, None], (64, 64)))
    across = footprint_bumpiness(tangent_normals(height, size), 0.5, 0.5, 1 / 16, 1 / 16, 12)
    assert across == pytest.approx(values[2], rel=1e-6)
    # A tilted but planar map: all normals equal, no bumpiness (only the spread counts).
    tilted = np.zeros((32, 32, 3))
    tilted[...] = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    assert footprint_bumpiness(tilted, 0.5, 0.5, 0.1, 0.1, 8) == pytest.approx(0.0, abs=1e-7)


# --- scalar sampling and gradient ------------------------------------------------------------


def _centres(rows: int, cols: int) -> tuple[np.ndarray, np.ndarray]:
    u = (np.arange(cols) + 0.5) / cols
    v = 1.0 - (np.arange(rows) + 0.5) / rows
    return np.broadcast_to(u[None, :], (rows, cols)), np.broadcast_to(v[:, None], (rows, cols))


def test_sample_scalar_hits_texel_centres_and_interpolates():
    rng = np.random.default_rng(9)
    field = rng.random((6, 9))
    u, v = _centres(6, 9)
    for r in range(6):
        for c in range(9):
            assert sample_scalar(field, u[r, c], v[r, c]) == pytest.approx(field[r, c], abs=1e-12)
    # Halfway between two horizontal centres, and clamped beyond the edge.
    mid = sample_scalar(field, (u[2, 3] + u[2, 4]) / 2, v[2, 3])
    assert mid == pytest.approx((field[2, 3] + field[2, 4]) / 2)
    assert sample_scalar(field, -0.3, 1.5) == field[0, 0]
    assert sample_scalar(field, 1.3, -0.5) == field[5, 8]


def test_sample_scalar_reproduces_ramps_between_texel_centres():
    """Bilinear interpolation is exact on a linear field inside the outermost texel centres (the
    closed form h = c u + d v), and the clamp makes it flat beyond them."""
    rows, cols = 20, 30
    u, v = _centres(rows, cols)
    ramp = np.ascontiguousarray(0.7 * u - 0.3 * v)
    for pu, pv in [(0.5, 0.5), (0.23, 0.71), (0.8, 0.15)]:
        assert sample_scalar(ramp, pu, pv) == pytest.approx(0.7 * pu - 0.3 * pv, abs=1e-12)
    edge = 0.5 / cols
    assert sample_scalar(ramp, 0.0, 0.5) == pytest.approx(sample_scalar(ramp, edge, 0.5), abs=1e-15)
