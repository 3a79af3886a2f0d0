"""Fields over the surface for the model's extensions (model.md 4.1, 4.2, 4.9, 4.11).

- Rain (4.9): droplets arriving over time as a homogeneous Poisson process in space and time.
- Drying (4.11): trail wetness decays as exp(-t / tau); tau = inf is the paper's permanent trail.
- Affinity (4.2): a multiplier A(u, v) >= 0 on the static retention force, from normally
  distributed noise (Kaneda et al. 1999), from the bump map (paper, Future Work) or from an image.
- Footprint bumpiness (4.1): the spread of the normals under a droplet's contact disc.
- A bilinear scalar sampler and its gradient in units per metre, for maps such as the height
  field or an affinity map.

Pure numpy (scipy for the smoothing) plus numba kernels that the dynamics can call; SI units;
randomness only from an explicit `numpy.random.Generator`.

Image convention for every map (as in surface.py): row 0 is the top edge (v = 1), column 0 the
left edge (u = 0); texel (r, c) is centred at u = (c + 0.5) / cols, v = 1 - (r + 0.5) / rows.
Surface-local metres: x = u * W along +u from the left edge, y = v * H along +v from the bottom.
"""

from __future__ import annotations

import math
from pathlib import Path

import numba
import numpy as np
from scipy.ndimage import gaussian_filter

from ..io.images import read_image
from ..texels import resample_bilinear
from .pinning import world_gaussian_field
from .sampling import bilinear_normal
from .surface import relative_luminance
from .trail import FASTMATH

# --- rain (model.md 4.9) -----------------------------------------------------------------------


def rain_arrivals(
    rng: np.random.Generator,
    rate: float,
    width: float,
    height: float,
    duration: float,
    radius_range: tuple[float, float],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Droplets arriving on a `width` x `height` metre surface during `duration` seconds.

    A homogeneous Poisson process at `rate` arrivals per m^2 per s:
    count N ~ Poisson(rate * width * height * duration); given N, every arrival is independent,
    with position uniform on the surface (x in [0, width), y in [0, height), surface-local
    metres), time uniform in [0, duration) and contact radius a uniform in
    [radius_range[0], radius_range[1]) metres (uniform in radius: a deliberately simple size
    distribution; equal radii give that radius exactly).

    Draws from `rng` in a fixed order (N, then x, y, t, a, each a block of N), so the same
    generator state always gives the same arrivals. Returns float64 arrays (N,) each:
    (x [m], y [m], radius [m], t [s]), all sorted by arrival time ascending (stable sort).
    """
    rmin, rmax = (float(r) for r in radius_range)
    if not rate >= 0.0 or not math.isfinite(rate):
        raise ValueError(f"rain rate must be a finite number >= 0 per m^2 per s, got {rate!r}")
    if not (width > 0.0 and height > 0.0) or not (math.isfinite(width) and math.isfinite(height)):
        raise ValueError(f"surface size must be positive metres, got {width!r} x {height!r}")
    if not duration >= 0.0 or not math.isfinite(duration):
        raise ValueError(f"duration must be a finite number of seconds >= 0, got {duration!r}")
    if not 0.0 < rmin <= rmax or not math.isfinite(rmax):
        raise ValueError(f"radius range must satisfy 0 < min <= max (metres), got {radius_range!r}")
    n = int(rng.poisson(rate * width * height * duration))
    x = rng.uniform(0.0, width, n)
    y = rng.uniform(0.0, height, n)
    t = rng.uniform(0.0, duration, n)
    radius = rng.uniform(rmin, rmax, n) if rmax > rmin else np.full(n, rmin)
    order = np.argsort(t, kind="stable")
    return x[order], y[order], radius[order], t[order]


# --- drying (model.md 4.11) --------------------------------------------------------------------


def drying_factor(dt: float, tau: float) -> float:
    """exp(-dt / tau): what wetness is multiplied by over `dt` seconds, time constant `tau` s.

    tau = inf gives exactly 1.0 (the paper's permanent trail). Factors compose exactly in time:
    drying_factor(a, tau) * drying_factor(b, tau) = drying_factor(a + b, tau).
    """
    if not dt >= 0.0:
        raise ValueError(f"dt must be >= 0 seconds, got {dt!r}")
    if not tau > 0.0:
        raise ValueError(f"drying time constant tau must be > 0 seconds (inf = never dries), got {tau!r}")
    if math.isinf(tau):
        return 1.0
    return math.exp(-dt / tau)


def dry_in_place(wetness: np.ndarray, dt: float, tau: float) -> None:
    """Multiply a wetness map (rows, cols), float32 (or float64), by drying_factor(dt, tau) in place.

    The product is formed in float64 and rounded once to the map's dtype, so a float32 map does
    not also accumulate the rounding of the factor itself. tau = inf leaves the map untouched.
    """
    factor = drying_factor(dt, tau)
    if factor == 1.0:
        return
    np.multiply(wetness, np.float64(factor), out=wetness, casting="same_kind")


# --- affinity fields (model.md 4.2) ------------------------------------------------------------


def _check_shape(shape: tuple[int, int]) -> tuple[int, int]:
    rows, cols = (int(s) for s in shape)
    if rows < 1 or cols < 1:
        raise ValueError(f"map shape must be (rows, cols) >= 1, got {shape!r}")
    return rows, cols


def noise_affinity(
    shape: tuple[int, int], sigma: float, correlation_texels: float, rng: np.random.Generator
) -> np.ndarray:
    """Normally distributed affinity noise (Kaneda et al. 1999): float64 (rows, cols), >= 0.

    A = max(0, 1 + sigma * z), z a field of independent standard normals (drawn from `rng`,
    rows * cols of them, always, so later draws do not depend on sigma) smoothed with a Gaussian
    of standard deviation `correlation_texels` texels (periodic edges, mode='wrap'; 0 = white
    noise), then shifted and scaled to zero sample mean and unit sample standard deviation.
    Before clipping, A therefore has mean exactly 1 and standard deviation exactly sigma
    (dimensionless). sigma = 0 gives all ones.
    """
    rows, cols = _check_shape(shape)
    if not sigma >= 0.0:
        raise ValueError(f"noise sigma must be >= 0, got {sigma!r}")
    if not correlation_texels >= 0.0:
        raise ValueError(f"correlation length must be >= 0 texels, got {correlation_texels!r}")
    z = rng.standard_normal((rows, cols))
    if sigma == 0.0:
        return np.ones((rows, cols))
    if correlation_texels > 0.0:
        z = gaussian_filter(z, sigma=correlation_texels, mode="wrap")
    z -= z.mean()
    std = z.std()
    if std > 0.0:
        z /= std
    return np.maximum(1.0 + sigma * z, 0.0)


def noise_affinity_over(
    points: np.ndarray, shape: tuple[int, int], sigma: float, correlation: float, rng: np.random.Generator
) -> np.ndarray:
    """`noise_affinity` for a chart whose metres are not true: z a Gaussian field of the surface's
    world points (n = rows * cols, 3), one per texel centre (`pinning.world_gaussian_field`, its
    autocorrelation exp(-r^2 / (4 s^2)) with s = `correlation` true metres, as the flat noise's is
    in texels), then shifted and scaled to zero sample mean and unit sample standard deviation:
    A = max(0, 1 + sigma * z), mean exactly 1 and standard deviation sigma before clipping."""
    rows, cols = _check_shape(shape)
    if sigma == 0.0:
        return np.ones((rows, cols))
    z = world_gaussian_field(points, 2.0 * correlation, rng).reshape(rows, cols)
    z -= z.mean()
    std = z.std()
    if std > 0.0:
        z /= std
    return np.maximum(1.0 + sigma * z, 0.0)


def bump_affinity(normals: np.ndarray, weight: float) -> np.ndarray:
    """Affinity from the bump map (paper, Future Work): float64 (rows, cols), >= 0.

    normals: unit tangent-space normals, float64 (rows, cols, 3) (re-normalised here).
    Bumpiness b = 1 - n_z per texel (0 where flat; dimensionless);
    A = max(0, 1 + weight * (b / mean(b) - 1)): mean 1, higher on bumpier texels for weight > 0.
    weight = 0 or a flat map (mean bumpiness 0) gives exactly ones.
    """
    if normals.ndim != 3 or normals.shape[2] != 3:
        raise ValueError(f"normals must be (rows, cols, 3), got {normals.shape}")
    rows, cols = normals.shape[:2]
    n = normals.astype(np.float64)
    nz = n[..., 2] / np.linalg.norm(n, axis=-1)
    bumpiness = np.maximum(1.0 - nz, 0.0)
    mean = bumpiness.mean()
    if weight == 0.0 or not mean > 0.0:
        return np.ones((rows, cols))
    return np.maximum(1.0 + weight * (bumpiness / mean - 1.0), 0.0)


def image_affinity(path: str | Path, shape: tuple[int, int]) -> np.ndarray:
    """An affinity map painted as an image: float64 `shape` = (rows, cols), >= 0.

    The image (grey or RGB, read as linear RGB by `read_image`) gives its relative luminance Y
    (surface.relative_luminance, clipped at >= 0), scaled so the image's mean maps to 1, then
    resampled bilinearly to `shape` with texel centres aligned (row 0 = v = 1 in both). A uniform
    image gives exactly ones, black texels give 0. An image that is black everywhere has no mean
    to scale by and is refused (ValueError).
    """
    rows, cols = _check_shape(shape)
    lum = np.maximum(relative_luminance(read_image(path)), 0.0)
    if not np.all(np.isfinite(lum)):
        raise ValueError(f"affinity image {path} has non-finite pixels")
    first = lum.flat[0]
    mean = first if np.all(lum == first) else lum.mean()
    if not mean > 0.0:
        raise ValueError(f"affinity image {path} is black everywhere: no affinity to scale to mean 1")
    return resample_bilinear(lum / mean, (rows, cols))


def combine_affinity(*maps: np.ndarray) -> np.ndarray:
    """The elementwise product of affinity maps of one shape, float64 (rows, cols).

    With no maps there is no shape to fill: refused (ValueError).
    """
    if not maps:
        raise ValueError("combine_affinity needs at least one map")
    out = np.array(maps[0], dtype=np.float64)
    for m in maps[1:]:
        if np.shape(m) != out.shape:
            raise ValueError(f"affinity maps differ in shape: {out.shape} vs {np.shape(m)}")
        out *= m
    return out


# --- footprint normals (model.md 4.1) ----------------------------------------------------------


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def footprint_bumpiness_metric(
    normals: np.ndarray, u: float, v: float, a: float, jxx: float, jxy: float, jyy: float,
    width: float, height: float, samples: int,
) -> float:
    """`footprint_bumpiness` on a chart that is not developable: the contact circle of radius a true
    metres, its points (a cos t, a sin t) in the local orthonormal frame taken into the chart by
    J^-1 = [[1/jxx, -jxy/(jxx jyy)], [0, 1/jyy]] (the metric at the centre, first order): an ellipse
    in uv, sheared where jxy is not 0. Otherwise as `footprint_bumpiness`, whose ellipse it is where
    J is the identity."""
    # The ellipse's uv radii along the frame's two axes: columns of J^-1 a, in uv units.
    uu = a / (jxx * width)  # true east -> uv
    uv_ = -a * jxy / (jxx * jyy * width)  # true north -> u (the shear)
    vv = a / (jyy * height)  # true north -> v
    count = samples + 1
    sx = np.empty(count)
    sy = np.empty(count)
    sz = np.empty(count)
    for k in range(count):
        if k == 0:
            pu, pv = u, v
        else:
            angle = 2.0 * math.pi * (k - 1) / samples
            c = math.cos(angle)
            s = math.sin(angle)
            pu = u + uu * c + uv_ * s
            pv = v + vv * s
        nx, ny, nz = bilinear_normal(normals, pu, pv)
        inv = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
        sx[k] = nx * inv
        sy[k] = ny * inv
        sz[k] = nz * inv
    return _mean_deviation(sx, sy, sz)


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def _mean_deviation(sx: np.ndarray, sy: np.ndarray, sz: np.ndarray) -> float:
    """The mean angle (radians) of unit vectors (sx, sy, sz) from their normalised sum; pi / 2
    where they cancel."""
    mx = np.sum(sx)
    my = np.sum(sy)
    mz = np.sum(sz)
    norm = math.sqrt(mx * mx + my * my + mz * mz)
    if norm == 0.0:
        return math.pi / 2.0
    mx /= norm
    my /= norm
    mz /= norm
    total = 0.0
    for k in range(len(sx)):
        cx = sy[k] * mz - sz[k] * my
        cy = sz[k] * mx - sx[k] * mz
        cz = sx[k] * my - sy[k] * mx
        dot = sx[k] * mx + sy[k] * my + sz[k] * mz
        total += math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), dot)
    return total / len(sx)


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def footprint_bumpiness(
    normals: np.ndarray, u: float, v: float, a_u: float, a_v: float, samples: int
) -> float:
    """Mean angular deviation (radians) of the normals under a contact disc from their mean.

    normals: float64 (rows, cols, 3) tangent-space normal map. The footprint is the centre
    (u, v) plus `samples` points evenly spaced in angle on the ellipse of radii (a_u, a_v) in uv
    units (a / W, a / H for a round disc of contact radius a metres), starting at +u. Each is
    sampled bilinearly (`bilinear_normal`, edge clamp) and normalised; the mean normal is their
    normalised sum; the result is the mean of the angles atan2(|n x m|, n . m) between each
    normal n and the mean m, over samples + 1 normals. Flat map -> 0.
    """
    count = samples + 1
    sx = np.empty(count)
    sy = np.empty(count)
    sz = np.empty(count)
    mx = 0.0
    my = 0.0
    mz = 0.0
    for k in range(count):
        if k == 0:
            pu, pv = u, v
        else:
            angle = 2.0 * math.pi * (k - 1) / samples
            pu = u + a_u * math.cos(angle)
            pv = v + a_v * math.sin(angle)
        nx, ny, nz = bilinear_normal(normals, pu, pv)
        inv = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
        sx[k] = nx * inv
        sy[k] = ny * inv
        sz[k] = nz * inv
        mx += sx[k]
        my += sy[k]
        mz += sz[k]
    norm = math.sqrt(mx * mx + my * my + mz * mz)
    if norm == 0.0:
        return math.pi / 2.0  # normals that cancel: no mean direction
    mx /= norm
    my /= norm
    mz /= norm
    total = 0.0
    for k in range(count):
        cx = sy[k] * mz - sz[k] * my
        cy = sz[k] * mx - sx[k] * mz
        cz = sx[k] * my - sy[k] * mx
        dot = sx[k] * mx + sy[k] * my + sz[k] * mz
        total += math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), dot)
    return total / count
