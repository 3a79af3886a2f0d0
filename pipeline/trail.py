"""The wet trail (paper 3.3.1, model.md section 6): capsules stamped into a wetness map.

A droplet of contact radius a moving from P0 to P1 wets the capsule {x : dist(x, P0P1) <= a}.
Coverage is anti-aliased over one texel; wetness keeps the maximum of all stamps, so stamping
order never matters (parallel stamping stays deterministic). numpy + numba, no Mitsuba.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# Segments are rows of (x0, y0, x1, y1, a) in surface metres: x along +u from the left edge,
# y along +v from the bottom edge.
SEGMENT_FIELDS = 5


def trail_shape(size: tuple[float, float], resolution: int) -> tuple[int, int]:
    """(rows, cols) of a wetness map with `resolution` texels on the surface's longer side."""
    longer = max(size)
    return max(1, round(resolution * size[1] / longer)), max(1, round(resolution * size[0] / longer))


@numba.njit(cache=True, inline="always")
def _segment_distance(px: float, py: float, x0: float, y0: float, x1: float, y1: float) -> float:
    dx = x1 - x0
    dy = y1 - y0
    length2 = dx * dx + dy * dy
    t = 0.0
    if length2 > 0.0:
        t = min(1.0, max(0.0, ((px - x0) * dx + (py - y0) * dy) / length2))
    ex = px - (x0 + t * dx)
    ey = py - (y0 + t * dy)
    return math.sqrt(ex * ex + ey * ey)


@numba.njit(cache=True, parallel=True)
def stamp_capsules(
    wetness: np.ndarray, segments: np.ndarray, width: float, height: float, bands: int
) -> None:
    """Stamp capsules into `wetness` (rows, cols) in place.

    segments: float64 (K, 5) rows (x0, y0, x1, y1, a), metres. width, height: the surface size
    in metres. The map is split into `bands` horizontal bands, one per thread, so each texel has
    one writer.
    """
    rows, cols = wetness.shape
    tw = width / cols
    th = height / rows
    texel = 0.5 * (tw + th)
    for band in numba.prange(bands):
        r_lo = band * rows // bands
        r_hi = (band + 1) * rows // bands
        for k in range(segments.shape[0]):
            x0, y0, x1, y1, a = segments[k, 0], segments[k, 1], segments[k, 2], segments[k, 3], segments[k, 4]
            reach = a + texel  # coverage fades to zero half a texel outside the contact line
            c0 = max(0, int(math.floor((min(x0, x1) - reach) / tw)))
            c1 = min(cols - 1, int(math.floor((max(x0, x1) + reach) / tw)))
            # y runs up the slope, rows run down the image.
            r0 = max(r_lo, int(math.floor((height - (max(y0, y1) + reach)) / th)))
            r1 = min(r_hi - 1, int(math.floor((height - (min(y0, y1) - reach)) / th)))
            for r in range(r0, r1 + 1):
                py = height - (r + 0.5) * th
                for c in range(c0, c1 + 1):
                    px = (c + 0.5) * tw
                    cover = (a - _segment_distance(px, py, x0, y0, x1, y1)) / texel + 0.5
                    if cover > 1.0:
                        cover = 1.0
                    if cover > wetness[r, c]:
                        wetness[r, c] = cover


def stamp_points(wetness: np.ndarray, x: np.ndarray, y: np.ndarray, width: float, height: float) -> None:
    """Point stamping: mark the one texel under each position fully wet (the bench's baseline)."""
    rows, cols = wetness.shape
    c = np.clip((x / width * cols).astype(np.int64), 0, cols - 1)
    r = np.clip(((height - y) / height * rows).astype(np.int64), 0, rows - 1)
    wetness[r, c] = 1.0


def roughness_map(wetness: np.ndarray, dry_roughness: float, wet_roughness: float) -> np.ndarray:
    """Roughness = lerp(dry, wet, W) (model.md section 6), float32 like the wetness."""
    w = np.clip(wetness, 0.0, 1.0).astype(np.float32)
    return (dry_roughness + (wet_roughness - dry_roughness) * w).astype(np.float32)
