"""The texel convention both stages share (model.md section 2), in numpy: how many texels a map
of a surface has, and bilinear lookups in it. A leaf: the simulation and the render both use it.

Texel (r, c) of a (rows, cols) map is centred at u = (c + 0.5) / cols, v = 1 - (r + 0.5) / rows
(row 0 is the top edge, v = 1); beyond the outermost texel centres the edge texels extend (clamp),
as the render's bitmap lookup does. The numba kernels' twin is `pipeline/sim/sampling.py`.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import map_coordinates


def longer_side_shape(size: tuple[float, float], texels: int, minimum: int = 1) -> tuple[int, int]:
    """(rows, cols) of a map of a `size` = (W, H) metre surface with `texels` on its longer side
    (each side at least `minimum`)."""
    width, height = size
    longer = max(width, height)
    return max(minimum, round(texels * height / longer)), max(minimum, round(texels * width / longer))


def texel_centres(rows: int, cols: int) -> np.ndarray:
    """(rows * cols, 2) uv of a map's texel centres, row-major, row 0 at v = 1 (the maps' convention)."""
    uu, vv = np.meshgrid((np.arange(cols) + 0.5) / cols, 1.0 - (np.arange(rows) + 0.5) / rows)
    return np.stack([uu.ravel(), vv.ravel()], axis=-1)


def _fractional(coords: np.ndarray, count: int) -> np.ndarray:
    """Fractional texel index of texel-centre coordinates, clamped to the outermost centres."""
    return np.clip(coords * count - 0.5, 0.0, count - 1.0)


def sample_bilinear(field: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """field (rows, cols, ...) at the points (u, v) (arrays of one shape): (len, ...) values.

    `scipy.ndimage.map_coordinates` (order 1) on the clamped fractional texel indices; a trailing
    axis (the channels of a normal map) is sampled channel by channel.
    """
    rows, cols = field.shape[:2]
    u, v = np.asarray(u, np.float64), np.asarray(v, np.float64)
    coords = np.stack([_fractional(1.0 - v, rows), _fractional(u, cols)])
    channels = field.reshape(rows, cols, -1)
    out = np.stack(
        [map_coordinates(channels[..., k], coords, order=1, mode="nearest") for k in range(channels.shape[2])],
        axis=-1,
    )
    return out.reshape(coords.shape[1:] + field.shape[2:])


def resample_bilinear(
    field: np.ndarray, shape: tuple[int, int], rows_out: np.ndarray | None = None, cols_out: slice = slice(None)
) -> np.ndarray:
    """field (rows, cols) resampled bilinearly to `shape`, texel centres aligned (the same uv), as
    float64: lerps a (1 - t) + b t along the columns, then the rows, so a field of ones stays
    exactly ones. `rows_out` (indices) and `cols_out` (a slice): only that part of the result,
    the same bytes as cutting it from the whole (the render patches its maps where they changed)."""
    src_rows, src_cols = field.shape
    rows, cols = shape
    fy = _fractional((np.arange(rows) + 0.5) / rows, src_rows)
    fx = _fractional((np.arange(cols) + 0.5) / cols, src_cols)[cols_out]
    if rows_out is not None:
        fy = fy[rows_out]
    r0 = fy.astype(np.int64)
    c0 = fx.astype(np.int64)
    r1 = np.minimum(r0 + 1, src_rows - 1)
    c1 = np.minimum(c0 + 1, src_cols - 1)
    ty = (fy - r0)[:, None]
    tx = (fx - c0)[None, :]
    top = field[r0][:, c0] * (1 - tx) + field[r0][:, c1] * tx
    bottom = field[r1][:, c0] * (1 - tx) + field[r1][:, c1] * tx
    return top * (1 - ty) + bottom * ty
