"""Heterogeneous pinning (model.md 4.13): a seeded field of advancing and receding contact angles per
material, and the contact-line integral that turns it into a drop's retention and sideways force.

Real surfaces carry defects, dust and residue, so theta_a and theta_r vary from place to place over
about a drop's size (ElSherbini & Jacobi 2006 measure the spread; Kaneda 1996's wettability lattice
is the graphics reading of it). The force of the contact line on a drop moving along e is Furmidge's,
taken point by point: gamma * sum over the line of cos(theta(s)) n(s) ds (the solid pulls the line
outward by gamma cos theta, n the outward normal in the plane), with theta = theta_a where
the line advances (n . e > 0) and theta_r where it recedes. A uniform field gives back
k gamma w (cos theta_r - cos theta_a) against e exactly; a varying one is averaged by a big drop's long
line (relative spread ~ 1 / sqrt(perimeter / correlation length)) and felt by a small drop, and its
part across e pulls the drop sideways towards more wettable ground: stick-slip and meander, from the
surface, not from noise on a velocity.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np
from scipy.ndimage import gaussian_filter

from ..texels import texel_centres
from .sampling import sample_scalar
from .trail import FASTMATH

# Per-material defaults of the spread and correlation length: models/physical_config.MATERIALS.
# The field is stored at this many texels per correlation length (bilinear lookup resolves it).
TEXELS_PER_LENGTH = 4.0
MAX_TEXELS = 2048
# Contact-line samples: at most half a correlation length apart, between these bounds (even, so the
# samples mirror front to rear and a uniform field has no sideways part).
MIN_SAMPLES = 8
MAX_SAMPLES = 64
MIN_GAP_DEG = 1.0  # theta_r stays at least this far below theta_a
# A field over a curved surface's world points (`world_gaussian_field`): lattice points each side of
# the nearest that the smoothing reads (its Gaussian is 1 % of its peak 3 sigma out), a table of
# independent normals the lattice hashes into (aliasing far apart: 2^18 slots), and an offset that
# keeps the hashed coordinates positive.
LATTICE_REACH = 3
NOISE_TABLE = 1 << 18
LATTICE_OFFSET = 1 << 40
WEIGHT_FLOOR = 1e-3


@dataclass(frozen=True)
class PinningField:
    """cos(theta_a) and cos(theta_r) maps, float64 (rows, cols), the maps' row convention (row 0 = v = 1)."""

    cos_a: np.ndarray
    cos_r: np.ndarray
    length: float  # correlation length, metres


def unit_gaussian_field(
    shape: tuple[int, int], sigma_texels: tuple[float, float], rng: np.random.Generator
) -> np.ndarray:
    """A stationary Gaussian random field of zero mean and unit variance (in expectation, not forced
    on the sample): white noise smoothed by a Gaussian of `sigma_texels` (rows, cols) standard
    deviations, periodic edges, divided by the smoothing's exact variance reduction (the squared
    norm of the discrete kernel). Its autocorrelation is exp(-r^2 / (4 sigma^2))."""
    z = rng.standard_normal(shape)
    sy, sx = sigma_texels
    z = gaussian_filter(z, sigma=(sy, sx), mode="wrap")
    impulse = np.zeros(shape)
    impulse[0, 0] = 1.0
    kernel = gaussian_filter(impulse, sigma=(sy, sx), mode="wrap")
    return z / math.sqrt(float(np.sum(kernel**2)))


@numba.njit(cache=True, inline="always")
def _lattice_slot(ix: int, iy: int, iz: int, key: np.uint64, mask: np.uint64) -> int:
    """The noise table's slot of lattice point (ix, iy, iz): a splitmix64 mix of the coordinates and
    the field's key (stands in for an infinite lattice of independent draws)."""
    h = key
    for c in (ix, iy, iz):
        h = (h ^ np.uint64(c + LATTICE_OFFSET)) * np.uint64(0x9E3779B97F4A7C15)
        h ^= h >> np.uint64(31)
    h ^= h >> np.uint64(30)
    h *= np.uint64(0xBF58476D1CE4E5B9)
    h ^= h >> np.uint64(27)
    h *= np.uint64(0x94D049BB133111EB)
    h ^= h >> np.uint64(31)
    return int(h & mask)


@numba.njit(cache=True, parallel=True, error_model="numpy")
def _smoothed_lattice_noise(points: np.ndarray, sigma: float, tables: np.ndarray, key: np.uint64) -> np.ndarray:
    """(k, n): sum_j z_j g(P - c_j) / sqrt(sum_j g(P - c_j)^2) at each point, for each of the k
    tables (rows): z_j a table's draw at the cubic lattice point c_j (spacing sigma), g the Gaussian
    of standard deviation sigma, the lattice points within LATTICE_REACH of the nearest one on each
    axis. The tables share the hashed slots (one pass), their draws independent: k independent fields."""
    n = points.shape[0]
    count = tables.shape[0]
    out = np.empty((count, n))
    mask = np.uint64(tables.shape[1] - 1)
    span = 2 * LATTICE_REACH + 1
    for i in numba.prange(n):
        weights = np.empty((3, span))
        nearest = np.empty(3, np.int64)
        for axis in range(3):
            f = points[i, axis] / sigma
            c = int(math.floor(f + 0.5))
            nearest[axis] = c
            for d in range(span):
                r = f - (c + d - LATTICE_REACH)
                weights[axis, d] = math.exp(-0.5 * r * r)
        total = np.zeros(count)
        norm = 0.0
        for a in range(span):
            for b in range(span):
                wab = weights[0, a] * weights[1, b]
                for c in range(span):
                    w = wab * weights[2, c]
                    if w < WEIGHT_FLOOR:  # the cube's corners, past 3.7 sigma: skipped, not hashed
                        continue
                    slot = _lattice_slot(nearest[0] + a, nearest[1] + b, nearest[2] + c, key, mask)
                    for f in range(count):
                        total[f] += w * tables[f, slot]
                    norm += w * w
        for f in range(count):
            out[f, i] = total[f] / math.sqrt(norm)
    return out


def world_gaussian_fields(points: np.ndarray, length: float, rng: np.random.Generator, count: int) -> np.ndarray:
    """(count, n): `count` independent `world_gaussian_field`s at the points, made in one pass."""
    tables = rng.standard_normal((count, NOISE_TABLE))
    key = np.uint64(rng.integers(0, 1 << 62))
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    return _smoothed_lattice_noise(pts, 0.5 * length, tables, key)


def world_gaussian_field(points: np.ndarray, length: float, rng: np.random.Generator) -> np.ndarray:
    """A stationary Gaussian random field of zero mean and unit variance at world points (n, 3)
    metres, built as the flat field is but in 3D: white noise on a cubic lattice smoothed by a
    Gaussian of sigma = length / 2, divided by the smoothing's exact variance reduction at the
    point, so its autocorrelation is exp(-r^2 / length^2) in the straight distance r between points
    (the lattice, sigma apart, leaves a ripple of 1e-4 in it). Where the surface's curvature radius
    is far above `length` that is the true distance, so on the surface the field is isotropic
    whatever its chart and continuous wherever the surface is (across a seam, over a pole).
    Deterministic: its draws come from `rng` (a table of normals and a key), any thread count."""
    return world_gaussian_fields(points, length, rng, 1)[0]


def field_shape(size: tuple[float, float], length: float) -> tuple[int, int]:
    """(rows, cols) of a field resolving `length` with TEXELS_PER_LENGTH texels, at most MAX_TEXELS a side."""
    width, height = size
    cols = int(min(MAX_TEXELS, max(8, math.ceil(TEXELS_PER_LENGTH * width / length))))
    rows = int(min(MAX_TEXELS, max(8, math.ceil(TEXELS_PER_LENGTH * height / length))))
    return rows, cols


def pinning_field(
    size: tuple[float, float], theta_a: float, theta_r: float, spread: float, length: float, seed: int,
    world_point: Callable[[np.ndarray], np.ndarray] | None = None,
) -> PinningField:
    """The seeded contact-angle field of a `size` (metres) surface: theta_a + spread * xi_a and
    theta_r + spread * xi_r (degrees), xi_a, xi_r independent unit Gaussian fields whose
    autocorrelation falls to 1/e at `length` metres (sigma = length / 2); theta_r is kept at least
    MIN_GAP_DEG below theta_a and both within (0, 180). spread = 0 gives the uniform angles.

    `world_point` (uv (n, 2) -> world points (n, 3)), for a chart whose metres are not true: the
    fields are then `world_gaussian_field`s of the surface's points, baked at the texel centres, so
    `length` is a true distance everywhere on the surface. Without it (a developable kind) they are
    smoothed white noise on the chart's grid, whose metres are true, periodic across its edges."""
    if not (spread >= 0.0 and length > 0.0):
        raise ValueError(f"pinning spread must be >= 0 and length > 0, got {spread!r}, {length!r}")
    rows, cols = field_shape(size, length)
    rng = np.random.default_rng([seed, 4_13])
    if world_point is None:
        sigma = (0.5 * length * rows / size[1], 0.5 * length * cols / size[0])
        xi_a = unit_gaussian_field((rows, cols), sigma, rng)
        xi_r = unit_gaussian_field((rows, cols), sigma, rng)
    else:
        points = np.asarray(world_point(texel_centres(rows, cols)), dtype=np.float64)
        xi_a, xi_r = world_gaussian_fields(points, length, rng, 2).reshape(2, rows, cols)
    ta = np.clip(theta_a + spread * xi_a, MIN_GAP_DEG + 0.5, 179.5)
    tr = np.clip(np.minimum(theta_r + spread * xi_r, ta - MIN_GAP_DEG), 0.5, 179.0)
    return PinningField(np.cos(np.radians(ta)), np.cos(np.radians(tr)), length)


def line_samples(a: float, length: float) -> int:
    """Contact-line samples for contact radius a: spaced at most length / 2, even, within bounds."""
    k = int(math.ceil(2.0 * math.pi * a / (0.5 * length)))
    k += k % 2
    return min(MAX_SAMPLES, max(MIN_SAMPLES, k))


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def true_to_chart(dx: float, dy: float, jxx: float, jxy: float, jyy: float) -> tuple[float, float]:
    """J^-1 (dx, dy): a true offset in the local orthonormal frame as chart metres (model.md 1)."""
    cy = dy / jyy
    return (dx - jxy * cy) / jxx, cy


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def contact_line_force_metric(
    cos_a: np.ndarray, cos_r: np.ndarray, px: float, py: float, a: float, ex: float, ey: float,
    width: float, height: float, samples: int, jxx: float, jxy: float, jyy: float, wrap_u: bool,
    wrap_v: bool = False,
) -> tuple[float, float]:
    """`contact_line_force` on a chart that is not developable: (ex, ey) and the contact circle of
    radius a are true metres in the local orthonormal frame, each point's offset taken into the chart
    by J^-1 at the centre (first order: the circle is an ellipse in the chart), u (v) read
    periodically where the chart's u (v) wraps."""
    px_e = -ey
    py_e = ex
    num_h = 0.0
    num_s = 0.0
    front = 0.0
    for j in range(samples):
        phi = (j + 0.5) * 2.0 * math.pi / samples
        c = math.cos(phi)
        s = math.sin(phi)
        cx, cy = true_to_chart(a * (c * ex + s * px_e), a * (c * ey + s * py_e), jxx, jxy, jyy)
        u = (px + cx) / width
        if wrap_u:
            u -= math.floor(u)
        v = (py + cy) / height
        if wrap_v:
            v -= math.floor(v)
        if c > 0.0:
            ct = sample_scalar(cos_a, u, v)
            front += c
        else:
            ct = sample_scalar(cos_r, u, v)
        num_h += ct * c
        num_s += ct * s
    return -num_h / front, num_s / front


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def contact_line_force(
    cos_a: np.ndarray, cos_r: np.ndarray, px: float, py: float, a: float, ex: float, ey: float,
    width: float, height: float, samples: int,
) -> tuple[float, float]:
    """(H, S): the contact line's Furmidge integral for a drop at (px, py) metres, contact radius a,
    about to move (or moving) along the unit vector (ex, ey).

    `samples` points at angles (j + 1/2) 2 pi / samples from e round the circle; front points
    (c = n . e > 0) read theta_a, rear points theta_r. With the front weights' sum C:
        H = -(sum_j cos(theta_j) c_j) / C     (the effective cos theta_r - cos theta_a, retention)
        S = (sum_j cos(theta_j) s_j) / C      (s_j = n . e_perp, e_perp = e turned +90 deg)
    Retention = k gamma w H against e, sideways force = k gamma w S along e_perp (towards the more
    wettable side, larger cos theta): for uniform angles H = cos theta_r - cos theta_a and S = 0, the
    closed form of 4.3."""
    # The identity metric: inlined, its divisions by 1 fold away, the same bits as before.
    return contact_line_force_metric(cos_a, cos_r, px, py, a, ex, ey, width, height, samples, 1.0, 0.0, 1.0,
                                     False, False)


def line_average(field: np.ndarray, size: tuple[float, float], x: np.ndarray, y: np.ndarray, a: float,
                 samples: int) -> np.ndarray:
    """The plain mean of `field` over circles of radius a centred at (x, y) (metres): what a contact
    line averages. For tests and diagnostics (the kernel uses contact_line_force)."""
    out = np.empty(len(x))
    for i in range(len(x)):
        total = 0.0
        for j in range(samples):
            phi = (j + 0.5) * 2.0 * math.pi / samples
            total += sample_scalar(field, (x[i] + a * math.cos(phi)) / size[0], (y[i] + a * math.sin(phi)) / size[1])
        out[i] = total / samples
    return out
