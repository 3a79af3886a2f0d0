"""Heterogeneous pinning (model.md 4.13): the field's statistics and the contact-line integral."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.sim.models.physical_config import MATERIALS
from pipeline.sim.pinning import (
    contact_line_force,
    line_average,
    line_samples,
    pinning_field,
    unit_gaussian_field,
)


def _autocorrelation(z: np.ndarray, lag: int) -> float:
    f = np.fft.fft2(z - z.mean())
    acf = np.fft.ifft2(f * np.conj(f)).real / z.size
    return float(0.5 * (acf[0, lag] + acf[lag, 0]) / acf[0, 0])


def test_unit_field_has_zero_mean_unit_variance_and_its_correlation_length():
    sigma = 4.0
    z = unit_gaussian_field((512, 512), (sigma, sigma), np.random.default_rng(1))
    assert abs(z.mean()) < 0.05
    assert abs(z.var() - 1.0) < 0.1  # not forced on the sample: the kernel's exact variance reduction
    # exp(-r^2 / (4 sigma^2)): 1/e at r = 2 sigma (the correlation length), e^-4 at 4 sigma.
    assert abs(_autocorrelation(z, 8) - math.exp(-1.0)) < 0.05
    assert abs(_autocorrelation(z, 16) - math.exp(-4.0)) < 0.03


def test_pinning_field_angles_spread_and_correlation_in_metres():
    size, length, spread = (0.3, 0.15), 2e-3, 5.0
    f = pinning_field(size, 40.0, 20.0, spread, length, seed=3)
    ta, tr = np.degrees(np.arccos(f.cos_a)), np.degrees(np.arccos(f.cos_r))
    assert f.cos_a.shape == (300, 600)  # 4 texels per correlation length
    assert abs(ta.mean() - 40.0) < 0.3 and abs(ta.std() - spread) < 0.3
    assert abs(tr.mean() - 20.0) < 0.3 and abs(tr.std() - spread) < 0.3
    assert np.all(tr < ta)
    texel = size[0] / f.cos_a.shape[1]
    assert abs(_autocorrelation(ta, round(length / texel)) - math.exp(-1.0)) < 0.06
    assert abs(np.corrcoef(ta.ravel(), tr.ravel())[0, 1]) < 0.05  # independent defects
    same = pinning_field(size, 40.0, 20.0, spread, length, seed=3)
    assert np.array_equal(same.cos_a, f.cos_a) and np.array_equal(same.cos_r, f.cos_r)
    other = pinning_field(size, 40.0, 20.0, spread, length, seed=4)
    assert not np.array_equal(other.cos_a, f.cos_a)
    flat = pinning_field(size, 40.0, 20.0, 0.0, length, seed=3)
    assert np.all(flat.cos_a == math.cos(math.radians(40.0))) and np.all(flat.cos_r == math.cos(math.radians(20.0)))


@pytest.mark.parametrize("material", sorted(MATERIALS))
def test_every_material_has_a_drop_sized_correlation_length(material):
    p = MATERIALS[material]
    assert 0.5e-3 <= p["pinning_length"] <= 5e-3 and 0.0 < p["pinning_spread"] <= 15.0


def test_uniform_angles_give_furmidge_exactly_and_no_sideways_pull():
    ca, cr = math.cos(math.radians(85.0)), math.cos(math.radians(60.0))
    cos_a, cos_r = np.full((16, 16), ca), np.full((16, 16), cr)
    for a, (ex, ey), k in ((1e-3, (0.0, -1.0), 8), (3e-3, (0.6, -0.8), 24), (5e-3, (1.0, 0.0), 64)):
        h, s = contact_line_force(cos_a, cos_r, 0.05, 0.05, a, ex, ey, 0.1, 0.1, k)
        assert abs(h - (cr - ca)) < 1e-14 and abs(s) < 1e-14


def test_sideways_pull_is_towards_the_more_wettable_side():
    # Right half (x > 5 cm) more wettable: larger cos theta for both angles. A drop moving down (-y)
    # has e_perp = +x: S > 0. Mirror the field: S < 0.
    cols = np.arange(64)
    right = (cols >= 32)[None, :] * np.ones((64, 1))
    cos_a = math.cos(math.radians(90.0)) + 0.2 * right
    cos_r = math.cos(math.radians(60.0)) + 0.2 * right
    h, s = contact_line_force(cos_a, cos_r, 0.05, 0.05, 2e-3, 0.0, -1.0, 0.1, 0.1, 16)
    assert s > 0.05
    h2, s2 = contact_line_force(cos_a[:, ::-1].copy(), cos_r[:, ::-1].copy(), 0.05, 0.05, 2e-3, 0.0, -1.0, 0.1, 0.1, 16)
    assert s2 == pytest.approx(-s) and h2 == pytest.approx(h)


def test_a_contact_line_averages_the_field_as_one_over_sqrt_of_its_perimeter_in_lengths():
    # Var of a line's mean of a field with correlation exp(-r^2 / l^2): sqrt(pi) l / P for P >> l,
    # the local variance for P << l. Measured over many circles of one seeded field.
    size, length = (0.4, 0.4), 2e-3
    z = unit_gaussian_field((800, 800), (2.0, 2.0), np.random.default_rng(5))  # l = 4 texels = 2 mm
    rng = np.random.default_rng(6)
    x, y = rng.uniform(0.02, 0.38, 1500), rng.uniform(0.02, 0.38, 1500)
    measured = {}
    for a in (0.05e-3, 4e-3, 8e-3):
        k = max(8, line_samples(a, length))
        measured[a] = float(np.std(line_average(z, size, x, y, a, 2 * k)))
    assert measured[0.05e-3] > 0.85  # a tiny line reads the local value: it sticks where it sits
    for a in (4e-3, 8e-3):
        expected = math.sqrt(math.sqrt(math.pi) * length / (2 * math.pi * a))
        assert abs(measured[a] / expected - 1.0) < 0.15
    assert abs(measured[4e-3] / measured[8e-3] - math.sqrt(2.0)) < 0.2
