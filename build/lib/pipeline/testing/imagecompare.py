"""Statistical image comparison at low sample counts (Mitsuba 3's test_renders.py method).

A test render of `spp` samples is compared, per pixel channel in CIE XYZ, with a reference mean
and per-sample variance rendered once at high spp through Mitsuba's `moment` integrator:
    z = |test - ref| * sqrt(spp / max(var, var_floor)),   p = 2 (1 - Phi(z))   (two-sided)
A channel passes when p exceeds the Sidak-corrected level alpha = 1 - (1 - 0.01)^(1 / pixels);
the image passes when at least 99.75 % of its channels pass. NVIDIA FLIP (HDR) is reported beside
it as a perceptual number a person can read; it never decides.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import colour
import numpy as np
from scipy.special import erfc

from ..io.images import to_srgb8, write_exr, write_png

_SRGB = colour.RGB_COLOURSPACES["sRGB"]


@dataclass(frozen=True)
class Thresholds:
    """How strict one comparison is. Cases override fields only with a comment saying why."""

    significance: float = 0.01
    """Family-wise chance of rejecting a correct image, before the Sidak correction."""
    pass_fraction: float = 0.9975
    """Share of pixel channels whose p-value must exceed the corrected level (Mitsuba: 99.75 %)."""
    variance_floor: float = 1e-4
    """Lower bound on the per-sample variance: keeps noiseless pixels (background, emitters)
    from turning float rounding into failures (Mitsuba uses the same floor)."""
    sample_budget: float = 2e6
    """Test spp = sample_budget / pixel count, Mitsuba's budget (about 870 spp at 48x48)."""

    def test_spp(self, width: int, height: int) -> int:
        return max(1, int(self.sample_budget // (width * height)))

    def override(self, **changes: float) -> Thresholds:
        return replace(self, **changes)


DEFAULT_THRESHOLDS = Thresholds()


@dataclass(frozen=True)
class Comparison:
    passed: bool
    pass_fraction: float
    """Share of pixel channels that passed."""
    alpha: float
    """The Sidak-corrected per-channel significance level."""
    p_values: np.ndarray
    """(H, W, 3) p-value of every XYZ channel."""
    flip: float
    """Mean HDR-FLIP error of test against reference (0 = identical)."""

    def __repr__(self) -> str:  # test reports print this, not a page of p-values
        return f"Comparison({self.summary()})"

    def summary(self) -> str:
        verdict = "pass" if self.passed else "FAIL"
        share = f"{100 * self.pass_fraction:.2f}% of channels pass (p > {self.alpha:.2e})"
        return f"{verdict}: {share}, HDR-FLIP {self.flip:.4f}"


def to_xyz(linear_rgb: np.ndarray) -> np.ndarray:
    """Linear Rec.709 RGB (H, W, 3) to CIE XYZ, float64."""
    return colour.RGB_to_XYZ(
        np.asarray(linear_rgb, dtype=np.float64), _SRGB, illuminant=_SRGB.whitepoint, apply_cctf_decoding=False
    )


def z_test(
    test_rgb: np.ndarray,
    ref_rgb: np.ndarray,
    var_xyz: np.ndarray,
    spp: int,
    thresholds: Thresholds = DEFAULT_THRESHOLDS,
) -> tuple[np.ndarray, float]:
    """Two-sided per-channel p-values (H, W, 3) and the Sidak level for this image's pixel count.

    test_rgb, ref_rgb: linear Rec.709 means; var_xyz: the reference's per-sample variance in XYZ,
    as Mitsuba's `moment` integrator measures it (second moment minus squared mean, per sample).
    """
    if test_rgb.shape != ref_rgb.shape or ref_rgb.shape != var_xyz.shape:
        raise ValueError(f"shapes differ: test {test_rgb.shape}, ref {ref_rgb.shape}, var {var_xyz.shape}")
    diff = np.abs(to_xyz(test_rgb) - to_xyz(ref_rgb))
    variance = np.maximum(var_xyz, thresholds.variance_floor)
    z = diff * np.sqrt(spp / variance)
    p = erfc(z / np.sqrt(2.0))
    pixels = test_rgb.shape[0] * test_rgb.shape[1]
    alpha = 1.0 - (1.0 - thresholds.significance) ** (1.0 / pixels)
    return p, alpha


def hdr_flip(test_rgb: np.ndarray, ref_rgb: np.ndarray) -> float:
    import flip_evaluator

    _, mean_error, _ = flip_evaluator.evaluate(
        np.ascontiguousarray(np.maximum(ref_rgb, 0), dtype=np.float32),
        np.ascontiguousarray(np.maximum(test_rgb, 0), dtype=np.float32),
        "HDR",
        applyMagma=False,
    )
    return float(mean_error)


def compare(
    test_rgb: np.ndarray,
    ref_rgb: np.ndarray,
    var_xyz: np.ndarray,
    spp: int,
    thresholds: Thresholds = DEFAULT_THRESHOLDS,
) -> Comparison:
    p, alpha = z_test(test_rgb, ref_rgb, var_xyz, spp, thresholds)
    fraction = float(np.mean(p > alpha))
    return Comparison(
        passed=fraction >= thresholds.pass_fraction,
        pass_fraction=fraction,
        alpha=alpha,
        p_values=p,
        flip=hdr_flip(test_rgb, ref_rgb),
    )


def write_failure_artifacts(
    folder: Path, name: str, test_rgb: np.ndarray, ref_rgb: np.ndarray, result: Comparison, magnify: float = 8.0
) -> Path:
    """Test, reference, magnified |difference| and p-value map, as EXR and PNG, in `folder/name/`."""
    out = folder / name
    out.mkdir(parents=True, exist_ok=True)
    diff = magnify * np.abs(test_rgb - ref_rgb)
    # log10 p-values mapped so that 0 (black) is "certainly different", 1 (white) "no evidence".
    evidence = np.clip(1.0 + np.log10(np.maximum(result.p_values, 1e-12)) / 12.0, 0.0, 1.0)
    failed = (result.p_values <= result.alpha).any(axis=-1)
    pvalue_rgb = np.repeat(evidence.min(axis=-1, keepdims=True), 3, axis=-1)
    pvalue_rgb[failed] = [1.0, 0.1, 0.1]  # failing pixels in red
    for label, image, linear in (
        ("test", test_rgb, True),
        ("ref", ref_rgb, True),
        (f"diff_x{magnify:g}", diff, True),
        ("pvalue", pvalue_rgb, False),
    ):
        write_exr(out / f"{label}.exr", {"RGB": np.ascontiguousarray(image, dtype=np.float32)})
        rgb8 = to_srgb8(image) if linear else np.round(np.clip(image, 0, 1) * 255).astype(np.uint8)
        write_png(out / f"{label}.png", rgb8)
    (out / "summary.txt").write_text(result.summary() + "\n")
    return out
