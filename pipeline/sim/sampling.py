"""Bilinear sampling of the maps in the simulation's texel convention (model.md section 2).

Texel (r, c) is centred at u = (c + 0.5) / cols, v = 1 - (r + 0.5) / rows; beyond the edges the
edge texels extend (clamp), as the render's bitmap lookup does. The kernels are numba, callable
from Python; `sample_normals` is the numpy form (`pipeline.texels`, which the render shares).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..texels import sample_bilinear
from .trail import FASTMATH


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def texel_corners(rows: int, cols: int, u: float, v: float) -> tuple[int, int, int, int, float, float]:
    """(r0, r1, c0, c1, tx, ty): the four texels around (u, v) and the weights between them,
    edge texels extended beyond the outermost texel centres (clamp)."""
    fx = min(max(u * cols - 0.5, 0.0), cols - 1.0)
    fy = min(max((1.0 - v) * rows - 0.5, 0.0), rows - 1.0)
    c0 = int(fx)
    r0 = int(fy)
    return r0, min(r0 + 1, rows - 1), c0, min(c0 + 1, cols - 1), fx - c0, fy - r0


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def bilinear_normal(normals: np.ndarray, u: float, v: float) -> tuple[float, float, float]:
    """Bilinear interpolation (not yet normalised) of a (rows, cols, 3) normal map at (u, v).

    Texel (r, c) is centred at u = (c + 0.5) / cols, v = 1 - (r + 0.5) / rows; beyond the
    edges the edge texels extend (clamp), as the render's bitmap lookup does.
    """
    r0, r1, c0, c1, tx, ty = texel_corners(normals.shape[0], normals.shape[1], u, v)
    w00 = (1.0 - tx) * (1.0 - ty)
    w01 = tx * (1.0 - ty)
    w10 = (1.0 - tx) * ty
    w11 = tx * ty
    nx = w00 * normals[r0, c0, 0] + w01 * normals[r0, c1, 0] + w10 * normals[r1, c0, 0] + w11 * normals[r1, c1, 0]
    ny = w00 * normals[r0, c0, 1] + w01 * normals[r0, c1, 1] + w10 * normals[r1, c0, 1] + w11 * normals[r1, c1, 1]
    nz = w00 * normals[r0, c0, 2] + w01 * normals[r0, c1, 2] + w10 * normals[r1, c0, 2] + w11 * normals[r1, c1, 2]
    return nx, ny, nz


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def sample_scalar(field: np.ndarray, u: float, v: float) -> float:
    """Bilinear interpolation of a (rows, cols) float64 map at (u, v), in the map's units.

    Texel (r, c) is centred at u = (c + 0.5) / cols, v = 1 - (r + 0.5) / rows; beyond the
    outermost texel centres the edge texels extend (clamp), exactly as `bilinear_normal`.
    """
    r0, r1, c0, c1, tx, ty = texel_corners(field.shape[0], field.shape[1], u, v)
    top = field[r0, c0] + tx * (field[r0, c1] - field[r0, c0])
    bottom = field[r1, c0] + tx * (field[r1, c1] - field[r1, c0])
    return top + ty * (bottom - top)


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def sample_normal(normals: np.ndarray, u: float, v: float) -> tuple[float, float, float]:
    """The unit normal N at (u, v): the bilinear interpolation, normalised (model.md section 2)."""
    nx, ny, nz = bilinear_normal(normals, u, v)
    inv = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
    return nx * inv, ny * inv, nz * inv


def sample_normals(normals: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectorised `sample_normal` in numpy: (n, 3) unit normals at arrays u, v (`texels.sample_bilinear`)."""
    n = sample_bilinear(normals, u, v)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _chart_weights(field: np.ndarray, u: float, v: float):
    """The chart field's bilinear corners and weights at (u, v): periodic in u, clamped in v."""
    rows = field.shape[0]
    cols = field.shape[1]
    fx = u * cols - 0.5
    if not 0.0 < fx < cols - 1.0:  # only near or past the seam: there the floor is not 0 (a division)
        fx -= cols * math.floor(fx / cols)
    fy = min(max((1.0 - v) * rows - 0.5, 0.0), rows - 1.0)
    c0 = min(int(fx), cols - 1)
    r0 = int(fy)
    c1 = c0 + 1 if c0 + 1 < cols else 0  # (c0 + 1) % cols without an integer division
    r1 = min(r0 + 1, rows - 1)
    tx = fx - c0
    ty = fy - r0
    w00 = (1.0 - tx) * (1.0 - ty)
    w01 = tx * (1.0 - ty)
    w10 = (1.0 - tx) * ty
    w11 = tx * ty
    return r0, r1, c0, c1, w00, w01, w10, w11


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def sample_chart(field: np.ndarray, u: float, v: float) -> tuple[float, ...]:
    """The chart field (`simulation.chart_field`, (rows, cols, 16)) at (u, v), bilinear, periodic in
    u (a curved chart's u is an angle round it) and clamped in v: local gravity (g_x, g_y, g_n),
    wind (w_x, w_y) and curvature (k_xx, k_xy, k_yy)."""
    r0, r1, c0, c1, w00, w01, w10, w11 = _chart_weights(field, u, v)
    return _chart_channels(field, r0, r1, c0, c1, w00, w01, w10, w11)


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _chart_channels(field: np.ndarray, r0, r1, c0, c1, w00, w01, w10, w11) -> tuple[float, ...]:
    """`sample_chart`'s eight channels, blended with the given corners and weights."""
    return (
        _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 0), _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 1),
        _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 2), _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 3),
        _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 4), _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 5),
        _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 6), _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 7),
    )


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def sample_chart_and_metric(field: np.ndarray, u: float, v: float, metric: bool) -> tuple[float, ...]:
    """`sample_chart`'s eight channels and, with `metric`, the metric (j_xx, j_xy, j_yy) and the turn
    (turn_x, turn_y) at (u, v) (zeros without: a developable kind's kernels never read them), blended
    with one set of corners and weights: `sample_chart`'s and `sample_metric`'s values in one lookup."""
    r0, r1, c0, c1, w00, w01, w10, w11 = _chart_weights(field, u, v)
    jxx = jxy = jyy = turn_x = turn_y = 0.0
    if metric:
        jxx = _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 10)
        jxy = _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 11)
        jyy = _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 12)
        turn_x = _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 13)
        turn_y = _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 14)
    g_x, g_y, g_n, w_x, w_y, kxx, kxy, kyy = _chart_channels(field, r0, r1, c0, c1, w00, w01, w10, w11)
    return g_x, g_y, g_n, w_x, w_y, kxx, kxy, kyy, jxx, jxy, jyy, turn_x, turn_y


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def sample_air(field: np.ndarray, u: float, v: float) -> tuple[float, float]:
    """The moving car's air (air_x, air_y) of the chart field at (u, v), sampled as `sample_chart`."""
    r0, r1, c0, c1, w00, w01, w10, w11 = _chart_weights(field, u, v)
    return (_blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 8), _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 9))


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def sample_metric(field: np.ndarray, u: float, v: float) -> tuple[float, float, float, float, float]:
    """The chart field's metric (j_xx, j_xy, j_yy) and frame turn per chart metre (turn_x, turn_y)
    at (u, v), sampled as `sample_chart` (periodic in u, clamped in v: at a pole the outermost
    texel centres, where j_xx is still above zero)."""
    r0, r1, c0, c1, w00, w01, w10, w11 = _chart_weights(field, u, v)
    return (
        _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 10), _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 11),
        _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 12), _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 13),
        _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, 14),
    )


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def metric_inverse(jxx: float, jxy: float, jyy: float) -> tuple[float, float, float]:
    """J^-1 = (i_xx, i_xy, i_yy) of the metric (j_xx, j_xy, j_yy), upper triangular as J: its two
    divisions independent, so neither waits for the other."""
    ixx = 1.0 / jxx
    iyy = 1.0 / jyy
    return ixx, -jxy * ixx * iyy, iyy


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def chart_move(field: np.ndarray, px: float, py: float, dx: float, dy: float, width: float,
               height: float) -> tuple[float, float, float, float]:
    """A drop at chart (px, py) metres moving (dx, dy) true metres in its frame (X^, V^): the chart
    point it reaches and (cos, sin) of the angle its frame turns on the way (model.md 1). The step is
    taken at its midpoint: the metric there, and the displacement turned into the midpoint's frame
    (half the turn), J^-1 of it. Components (a, b) in the old frame are (a cos + b sin, b cos - a sin)
    in the new one: parallel transport, so a free drop follows a geodesic; second order in the step."""
    jxx, jxy, jyy, _, _ = sample_metric(field, px / width, py / height)
    ixx, ixy, iyy = metric_inverse(jxx, jxy, jyy)
    cx = ixx * dx + ixy * dy
    cy = iyy * dy
    jxx, jxy, jyy, turn_x, turn_y = sample_metric(field, (px + 0.5 * cx) / width, (py + 0.5 * cy) / height)
    ixx, ixy, iyy = metric_inverse(jxx, jxy, jyy)
    c, s = _cos_sin(0.5 * (turn_x * cx + turn_y * cy))
    rx = dx * c + dy * s
    ry = dy * c - dx * s
    cx = ixx * rx + ixy * ry
    cy = iyy * ry
    c, s = _cos_sin(turn_x * cx + turn_y * cy)
    return px + cx, py + cy, c, s


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def chart_move_between(px: float, py: float, dx: float, dy: float, cx0: float, cy0: float, turn_x0: float,
                       turn_y0: float, ixx1: float, ixy1: float, iyy1: float, turn_x1: float,
                       turn_y1: float) -> tuple[float, float, float, float]:
    """`chart_move` by the trapezoid rule instead of the midpoint, for a kernel that looks its values
    up where a step ends anyway: (cx0, cy0) = J^-1 (dx, dy) with J and the turn (turn_x0, turn_y0) at
    the start (px, py), and J^-1 and the turn (..1) at the end that predicts, px + cx0. The chart step
    is the mean of J^-1 of the displacement in the start's frame and in the end's (turned by the
    mean turn), and the frame's turn over it likewise: second order in the step, as the midpoint's,
    with one lookup a step where that takes two. The end's values then serve the next step; it starts
    O(step^2) from where they were read, which its own step sees only at third order."""
    tx = 0.5 * (turn_x0 + turn_x1)
    ty = 0.5 * (turn_y0 + turn_y1)
    c, s = _cos_sin(tx * cx0 + ty * cy0)
    rx = dx * c + dy * s
    ry = dy * c - dx * s
    cx = 0.5 * (cx0 + ixx1 * rx + ixy1 * ry)
    cy = 0.5 * (cy0 + iyy1 * ry)
    c, s = _cos_sin(tx * cx + ty * cy)
    return px + cx, py + cy, c, s


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _cos_sin(angle: float) -> tuple[float, float]:
    """(cos, sin) of `angle`; no calls where the frame does not turn (a flat chart): cos 0 = 1 and
    sin(+-0) = +-0 exactly, so the result is the same."""
    if angle == 0.0:
        return 1.0, angle
    return math.cos(angle), math.sin(angle)


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def across_pole(px: float, py: float, width: float, height: float) -> tuple[float, float, bool]:
    """A chart point past a pole (y < 0 or y > H on a kind with `poles`) as the point it is on the
    surface: half way round (x + W / 2, not yet wrapped) and as far back from the pole, and whether
    it crossed (then the drop's frame there is turned half round: its velocity components flip)."""
    if py > height:
        return px + 0.5 * width, 2.0 * height - py, True
    if py < 0.0:
        return px + 0.5 * width, -py, True
    return px, py, False


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _blend(field, r0, r1, c0, c1, w00, w01, w10, w11, k) -> float:
    return w00 * field[r0, c0, k] + w01 * field[r0, c1, k] + w10 * field[r1, c0, k] + w11 * field[r1, c1, k]


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def chart_off(outline: np.ndarray, u: float, v: float) -> bool:
    """Whether (u, v) is off the surface: its nearest texel of the outline (`simulation.chart_outline`;
    periodic in u, clamped in v, as `sample_chart`) lies outside every face of the chart."""
    rows = outline.shape[0]
    cols = outline.shape[1]
    c = int(math.floor(u * cols))
    if c < 0 or c >= cols:  # past the seam: the integer division only there
        c %= cols
    r = min(max(int(math.floor((1.0 - v) * rows)), 0), rows - 1)
    return outline[r, c] == 0
