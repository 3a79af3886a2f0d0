"""Denoising a rendered frame with Intel Open Image Denoise (`pyoidn`).

OIDN's `RT` filter on the HDR beauty, guided by the first-hit albedo and shading-normal AOVs
(the `aov` integrator wrapper renders them whenever `render.denoise` is on). It runs on an OIDN
CPU device with a fixed thread count (DENOISE_THREADS), so the same inputs give the same bytes
on every run and machine of the same CPU kind (tests/render/test_denoise.py checks it).

A denoiser has an error of its own: it smooths away detail that looks like noise. On a frame
already clean (split at the drops, sampled adaptively) that error is larger than the noise it
removes (docs/rendering.md: the default shot at 160x90 split, 64 spp: RMSE 0.0017 noisy, 0.0020
denoised; OIDN run on the 2048 spp reference itself is 0.0012 off it). Where the frame comes with
each pixel's variance (the spread of its passes: an adaptive frame's, or a frame of more than 64
spp, rendered in sets of 64 when denoised), `keep_cleaner` mixes the render back in by
the two errors: a clean frame keeps its detail, a noisy one takes the denoised image (measured on
the default shot at 160x90, split, threshold 0.02: 0.0021 noisy, 0.0024 denoised before, 0.0022 now).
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


# Pixels per side of the window over which `keep_cleaner` estimates the two errors: a pixel's
# variance from a few passes is itself noisy. Measured at 160x90 (default and window_rain, 16 and
# 64 spp, split and not, each pixel's variance from two halves of the frame): 3 to 15 within 5 % of
# each other where the render is clean; below 9 the mix came out worse than OIDN alone on the
# noisiest frames (window_rain unsplit, 16 spp).
KEEP_WINDOW = 9


def _color(beauty_rgb: np.ndarray) -> np.ndarray:
    """The beauty as OIDN takes it: float32, contiguous, NaN, infinities and negatives made 0."""
    return np.ascontiguousarray(np.maximum(np.nan_to_num(beauty_rgb, nan=0.0, posinf=0.0), 0), np.float32)


def keep_cleaner(render: np.ndarray, denoised: np.ndarray, variance: np.ndarray) -> tuple[np.ndarray, float]:
    """(H, W, 3) float32 mix of the render and its denoised image, and the mean weight the render
    got. `variance` (H, W) is that of each render pixel's mean luminance. Of two estimates, one
    unbiased with variance v and one with an error e independent of it, the mix with the least
    mean squared error gives the first the weight e^2 / (e^2 + v); e^2 is estimated as the mean
    (denoised - render)^2 less v (their difference holds both errors), both over KEEP_WINDOW^2
    pixels, in luminance."""
    r = _color(render).astype(np.float64)
    d = denoised.astype(np.float64)
    gap = uniform_filter(np.square((d - r) @ LUMINANCE), KEEP_WINDOW, mode="nearest")
    v = uniform_filter(np.asarray(variance, np.float64), KEEP_WINDOW, mode="nearest")
    own = np.maximum(gap - v, 0.0)
    total = own + v
    weight = np.divide(own, total, out=np.zeros_like(total), where=total > 0)
    return (d + weight[..., None] * (r - d)).astype(np.float32), float(weight.mean())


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
