"""The statistical comparison itself, on synthetic images with known noise (no rendering)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.testing.imagecompare import DEFAULT_THRESHOLDS, compare, to_xyz, write_failure_artifacts

pytestmark = pytest.mark.image

SHAPE = (36, 64, 3)
SPP = 256


def noisy(mean_rgb: np.ndarray, var_xyz: np.ndarray, spp: int, rng: np.random.Generator) -> np.ndarray:
    """A test image whose XYZ error has exactly per-sample variance var_xyz / spp."""
    xyz = to_xyz(mean_rgb) + rng.normal(size=mean_rgb.shape) * np.sqrt(var_xyz / spp)
    return np.linalg.solve(to_xyz(np.eye(3)).T, xyz.reshape(-1, 3).T).T.reshape(mean_rgb.shape)


@pytest.fixture
def reference():
    rng = np.random.default_rng(0)
    mean = rng.uniform(0.1, 0.9, SHAPE)
    var = rng.uniform(0.01, 0.2, SHAPE)
    return mean, var


def test_unbiased_noise_passes_at_many_seeds(reference):
    mean, var = reference
    for seed in range(20):
        result = compare(noisy(mean, var, SPP, np.random.default_rng(seed)), mean, var, SPP)
        assert result.passed, (seed, result.summary())


def test_small_bias_in_a_few_percent_of_pixels_fails(reference):
    mean, var = reference
    test = noisy(mean, var, SPP, np.random.default_rng(1))
    test[:2, :, :] += 8 * np.sqrt(var[:2, :, :].max() / SPP)  # 2 of 36 rows, 8 sigma brighter
    result = compare(test, mean, var, SPP)
    assert not result.passed
    assert 0.9 < result.pass_fraction < 0.9975


def test_sidak_level_and_pass_fraction_follow_the_table(reference):
    mean, var = reference
    result = compare(mean, mean, var, SPP)
    pixels = SHAPE[0] * SHAPE[1]
    assert result.alpha == pytest.approx(1 - (1 - DEFAULT_THRESHOLDS.significance) ** (1 / pixels))
    assert result.pass_fraction == 1.0 and result.flip == pytest.approx(0.0, abs=1e-6)
    assert DEFAULT_THRESHOLDS.test_spp(48, 48) == 868  # Mitsuba's budget: 2e6 samples


def test_variance_floor_keeps_noiseless_pixels_from_failing_on_rounding(reference):
    mean, _ = reference
    zero_var = np.zeros(SHAPE)
    rounded = mean.astype(np.float16).astype(np.float64)  # as a half-float reference stores it
    assert compare(rounded, mean, zero_var, SPP).passed


def test_failure_artifacts_are_written_for_a_person(tmp_path, reference):
    mean, var = reference
    wrong = mean * 1.5
    result = compare(wrong, mean, var, SPP)
    folder = write_failure_artifacts(tmp_path, "case", wrong, mean, result)
    names = sorted(p.name for p in folder.iterdir())
    for stem in ("test", "ref", "diff_x8", "pvalue"):
        assert f"{stem}.exr" in names and f"{stem}.png" in names
    assert "FAIL" in (folder / "summary.txt").read_text()
