"""Denoising a rendered frame with Intel Open Image Denoise (`pyoidn`).

OIDN's `RT` filter on the HDR beauty, guided by the first-hit albedo and shading-normal AOVs
(the `aov` integrator wrapper renders them whenever `render.denoise` is on). It runs on an OIDN
CPU device with a fixed thread count (DENOISE_THREADS), so the same inputs give the same bytes
on every run and machine of the same CPU kind (tests/render/test_denoise.py checks it).

A denoiser has an error of its own: it smooths away detail that looks like noise. On a frame
already clean (split at the drops, sampled adaptively) that error is larger than the noise it
removes (docs/rendering.md: the default shot at 160x90 split, 64 spp: RMSE 0.0017 noisy, 0.0020
denoised; OIDN run on the 2048 spp reference itself is 0.0012 off it). A frame comes with each
pixel's variance: the spread of its passes where it has several (an adaptive frame, or a frame of
more than 64 spp, rendered in sets of 64 when denoised), else the spread of its samples
(`sample_variance`). `keep_cleaner` mixes the render back in where the denoiser changed it by more
than the noise it took off (`noise_passed` measures how much of the noise it leaves: on clean
frames nearly all): a clean frame keeps its detail, a noisy one takes the denoised image.
"""

from __future__ import annotations

import threading

import numpy as np
from scipy.ndimage import uniform_filter

from ..config import InputError
from .adaptive import LUMINANCE

# OIDN's CPU device threads. Fixed, so a denoised frame never depends on the machine's core
# count (measured: 1, 2 and the default thread count gave identical bytes with OIDN 2.5.1 here,
# but OIDN does not promise it); 4 keeps a 640x360 frame well under a second on 2 cores.
DENOISE_THREADS = 4

_lock = threading.Lock()
_device = None  # (pyoidn module, committed CPU device, RT filter), made on first use


def _fail(reason: str) -> InputError:
    return InputError(f"--denoise (render.denoise): {reason}")


def oidn_version() -> str:
    """The OIDN library version pyoidn bundles, e.g. '2.5.1' (the EXR header's `denoised`)."""
    try:
        from pyoidn.version import oidn_version as version
    except ImportError as exc:
        raise _fail(f"the pyoidn package is not installed ({exc}); `pip install pyoidn`") from None
    return str(version)


def _filter():
    global _device
    if _device is None:
        try:
            import pyoidn
        except ImportError as exc:
            raise _fail(f"the pyoidn package is not installed ({exc}); `pip install pyoidn`") from None
        try:
            device = pyoidn.Device(pyoidn.OIDN_DEVICE_TYPE_CPU)
            _check(device, "creating its CPU device")
            device.set_int("numThreads", DENOISE_THREADS)
            device.commit()
            _check(device, "committing its CPU device")
            flt = pyoidn.Filter(device, pyoidn.OIDN_FILTER_TYPE_RT)
            _check(device, "creating the RT filter")
        except InputError:
            raise
        except Exception as exc:  # the shared library does not load, no CPU support, ...
            raise _fail(f"Open Image Denoise does not start: {exc}") from None
        _device = (pyoidn, device, flt)
    return _device


def _check(device, doing: str) -> None:
    error = device.get_error()
    if error:
        raise _fail(f"Open Image Denoise failed {doing}: {error}")


# Pixels per side of the window over which `keep_cleaner` estimates its terms: a pixel's variance
# from a few passes is itself noisy. Measured at 160x90 (default and window_rain, 16 and 64 spp,
# split and not, each pixel's variance from two halves of the frame): 3 to 15 within 5 % of each
# other where the render is clean; below 9 the mix came out worse than OIDN alone on the noisiest
# frames (window_rain unsplit, 16 spp).
KEEP_WINDOW = 9
# The probe that measures how much of a pixel's noise the denoiser passes through: each pixel
# moved by this fraction of its noise's standard deviation, up or down at random (fixed seed).
# Measured at 160x90, 128 and 256 spp (both shots, split and not): 0.3 and 1.0 within 2 % of each
# other, 0.3 the better on window_rain; 3.0 leaves out more of what OIDN passes (its J lower).
PROBE_SCALE = 0.3
PROBE_SEED = 20261221
# The fewest samples of a pixel whose measured variance the mix trusts when camera paths do not
# split (render.split): two sets of 64. Unsplit, a drop's reflection is reached by one sample in
# twelve, and with sets of 16 both sets of a pixel often miss it: the pixel looks clean while it is
# not (at 32 spp, two sets of 16, the default shot's unsplit frame mixed came out 0.0046 against
# 0.0041 by OIDN alone, 160x90). Split, no such rare choice is left, and the mix measured at or
# below both at 32 spp (default 0.00246 against 0.00246 and 0.00268, window_rain 0.00465 against
# 0.00500 and 0.00577), so there every pixel's variance is trusted.
KEEP_MIN_SPP = 128
# The fewest samples of a frame of one pass that the mix weighs (by its samples' spread,
# `sample_variance`); below, OIDN's image stands. The mix costs a second OIDN run (the probe), about
# a third of a 16 spp split frame's render and under a tenth of a 64 spp one's (OIDN: 2.9 us of CPU
# a pixel). Measured (split, RMSE OIDN alone -> mixed): at 16 spp it won 0.4-3.5 % (160x90 default
# 0.00352 -> 0.00344, window_rain 0.00721 -> 0.00696; 640x360 0.00279 -> 0.00278, 0.00408 ->
# 0.00403), less than that time buys in samples; at 64 spp 2-18 % (160x90 0.00204 -> 0.00169,
# 0.00433 -> 0.00356; 640x360 0.00157 -> 0.00153, 0.00211 -> 0.00200).
ONE_PASS_MIN_SPP = 64


def variance_trusted(spp: np.ndarray | int, splits: bool) -> np.ndarray:
    """Where the mix may weigh a pixel's measured variance: everywhere when camera paths split
    (render.split), else in its pixels of KEEP_MIN_SPP samples and more."""
    return np.asarray(spp) >= KEEP_MIN_SPP if not splits else np.ones(np.shape(spp), bool)


def sample_variance(mean_luminance: np.ndarray, second_moment: np.ndarray, spp: int) -> np.ndarray:
    """(H, W) variance of each pixel's mean luminance in a frame of one pass of `spp` samples, from
    the mean and second moment of its samples' luminance (integrators.luminance_moment_integrator):
    (E[Y^2] - E[Y]^2) / (spp - 1), the spread the samples would have if they were independent. A
    stratified set spreads less than that, so this errs high (on the shots at 160x90, 64 spp
    `multijitter` split: 3.3x the variance measured over 12 seeds on the default shot, 6.5x on
    window_rain), which leans the mix to the denoised image, never to a noisy render."""
    m2 = np.asarray(second_moment, np.float64)
    y = np.asarray(mean_luminance, np.float64)
    return np.maximum(m2 - y * y, 0.0) / max(spp - 1, 1)


def _color(beauty_rgb: np.ndarray) -> np.ndarray:
    """The beauty as OIDN takes it: float32, contiguous, NaN, infinities and negatives made 0."""
    return np.ascontiguousarray(np.maximum(np.nan_to_num(beauty_rgb, nan=0.0, posinf=0.0), 0), np.float32)


def _window_variance(variance: np.ndarray) -> np.ndarray:
    """(H, W) each pixel's variance v as the mean over its KEEP_WINDOW^2 pixels, float64."""
    return np.maximum(uniform_filter(np.asarray(variance, np.float64), KEEP_WINDOW, mode="nearest"), 0.0)


def keep_cleaner(
    render: np.ndarray, denoised: np.ndarray, variance: np.ndarray, passed: np.ndarray | float = 0.0,
    trusted: np.ndarray | bool = True,
) -> tuple[np.ndarray, float]:
    """(H, W, 3) float32 mix d + w (r - d) of the render r and its denoised image d, and the mean
    weight w the render got. `variance` (H, W) is v, that of each render pixel's mean luminance;
    `passed` (H, W) the share J of its noise the denoiser passes through (dd/dr, `noise_passed`);
    `trusted` (H, W) where v is (KEEP_MIN_SPP): elsewhere w = 0, the denoised image.
    The mix with the least expected squared error has w = E[(d - t)(d - r)] / E[(d - r)^2] (t the
    true image), and E[(d - t)(d - r)] = E[(d - r)^2] - v (1 - J) (Stein's lemma: the noise's
    covariance with d is v J), so w = 1 - v (1 - J) / E[(d - r)^2]: the render is kept where the
    denoiser changed it by more than the noise it took off. Each term is a mean over KEEP_WINDOW^2
    pixels, in luminance."""
    r = _color(render).astype(np.float64)
    d = denoised.astype(np.float64)
    gap = uniform_filter(np.square((d - r) @ LUMINANCE), KEEP_WINDOW, mode="nearest")
    v = _window_variance(variance)
    taken = v * (1.0 - np.clip(passed, 0.0, 1.0))
    weight = np.clip(1.0 - np.divide(taken, gap, out=np.ones_like(gap), where=gap > 0), 0.0, 1.0)
    weight = np.where(trusted, weight, 0.0)
    return (d + weight[..., None] * (r - d)).astype(np.float32), float(weight.mean())


# What the probe (`noise_passed`: one more OIDN run) costs, in samples of every pixel: OIDN takes
# 2.6-2.9 us of CPU a pixel, a sample 0.23-0.40 us (both shots, 160x90 and 640x360, split, this
# machine's llvm variant), about 9 samples; halved, so that a probe is skipped only where it clearly
# cannot pay (`probe_pays`; on a GPU a sample is cheaper still, the probe dearer).
PROBE_COST_SPP = 4.5


def probe_pays(render: np.ndarray, denoised: np.ndarray, variance: np.ndarray, spp: np.ndarray | int,
               trusted: np.ndarray | bool = True) -> bool:
    """Whether measuring what the denoiser passes (`noise_passed`) can win more than its time would
    in samples. Whatever it measures, it moves each pixel's mix weight within [0, 1], so it lowers
    the frame's expected squared error by at most E[(d - r)^2], the render's and the denoised
    image's squared distance, over the trusted pixels; PROBE_COST_SPP more samples a pixel would
    lower it by the share c / (1 + c), c = PROBE_COST_SPP / spp, of the frame's squared error, which
    the render's variance v stands for (for a frame of one pass v errs high: the probe is then the
    more often skipped, where a clean render and its denoised image all but agree). Measured (64 spp
    split, E[(d - r)^2] / v against a threshold of 0.066): 160x90 0.13 and 0.19, where the probe won
    21 and 23 % of the squared error; 640x360 0.037 and 0.021, where it won 3 and 5 % for a tenth of
    the frame's time."""
    trusted = np.broadcast_to(np.asarray(trusted, bool), np.shape(variance))
    if not trusted.any():
        return False
    gap = np.square((np.asarray(denoised, np.float64) - _color(render)) @ LUMINANCE)
    most_won = float(np.where(trusted, gap, 0.0).mean())
    cost = PROBE_COST_SPP / max(float(np.mean(spp)), 1.0)
    samples_win = float(np.asarray(variance, np.float64)[trusted].mean()) * cost / (1.0 + cost)
    return most_won > samples_win


def noise_passed(render: np.ndarray, denoised: np.ndarray, variance: np.ndarray, denoiser) -> np.ndarray:
    """(H, W) the share of each pixel's noise that `denoiser` (an image -> image function) leaves
    in its output, its derivative dd/dr at the pixel: the render moved by +-PROBE_SCALE of each
    pixel's noise (grey, the sign random), denoised again, the change in luminance over the move,
    times the sign, averaged over KEEP_WINDOW^2 pixels (Monte Carlo SURE: the signs of other
    pixels average out)."""
    r = _color(render).astype(np.float64)
    sign = np.random.default_rng(PROBE_SEED).choice([-1.0, 1.0], size=r.shape[:2])
    v = _window_variance(variance)
    # A pixel with (almost) no noise still moves by a thousandth of its value: its J then hardly
    # counts (taken = v (1 - J)), and it must not blow up its neighbours' window mean.
    floor = 1e-3 * np.maximum(r @ LUMINANCE, 1e-2)
    step = PROBE_SCALE * np.maximum(np.sqrt(v), floor)
    moved = np.asarray(denoiser(np.maximum(r + (sign * step)[..., None], 0.0)), np.float64)
    change = (moved - np.asarray(denoised, np.float64)) @ LUMINANCE
    return uniform_filter(sign * change / step, KEEP_WINDOW, mode="nearest")


def denoise(beauty_rgb: np.ndarray, albedo: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Denoise a linear HDR beauty (H, W, 3) guided by its albedo (in [0, 1]) and shading
    normals (world space, in [-1, 1]); returns float32 (H, W, 3). Raises InputError naming
    --denoise when pyoidn is missing or OIDN fails."""
    color = _color(beauty_rgb)
    if color.ndim != 3 or color.shape[-1] != 3:
        raise ValueError(f"denoise: beauty must be (H, W, 3), got {color.shape}")
    alb = np.ascontiguousarray(np.clip(np.nan_to_num(albedo), 0, 1), np.float32)
    nrm = np.ascontiguousarray(np.clip(np.nan_to_num(normal), -1, 1), np.float32)
    if alb.shape != color.shape or nrm.shape != color.shape:
        raise ValueError(f"denoise: albedo {alb.shape} and normal {nrm.shape} must match beauty {color.shape}")
    output = np.empty_like(color)
    with _lock:
        pyoidn, device, flt = _filter()
        try:
            fmt = pyoidn.OIDN_FORMAT_FLOAT3
            flt.set_image(pyoidn.OIDN_IMAGE_COLOR, color, fmt)
            flt.set_image(pyoidn.OIDN_IMAGE_ALBEDO, alb, fmt)
            flt.set_image(pyoidn.OIDN_IMAGE_NORMAL, nrm, fmt)
            flt.set_image(pyoidn.OIDN_IMAGE_OUTPUT, output, fmt)
            flt.set_bool("hdr", True)
            flt.set_quality(pyoidn.OIDN_QUALITY_HIGH)
            flt.commit()
            _check(device, "setting up the filter")
            flt.execute()
            _check(device, "denoising")
        except InputError:
            raise
        except Exception as exc:
            raise _fail(f"Open Image Denoise failed: {exc}") from None
    return output
