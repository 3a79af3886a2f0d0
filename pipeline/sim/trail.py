"""The wet trail (paper 3.3.1, model.md section 6): capsules stamped into a wetness map.

A droplet of contact radius a moving from P0 to P1 wets the capsule {x : dist(x, P0P1) <= a}.
Coverage is anti-aliased over one texel; wetness keeps the maximum of all stamps, so stamping
order never matters (parallel stamping stays deterministic). numpy + numba, no Mitsuba.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..texels import longer_side_shape

# Segments are rows of (x0, y0, x1, y1, a) in surface metres: x along +u from the left edge,
# y along +v from the bottom edge, a the contact radius.
SEGMENT_FIELDS = 5
STRIPE = 4  # rows per stripe when stamping in parallel
# The kernels' numba fastmath flags: none, IEEE arithmetic. With fused multiply-adds allowed
# ("contract"), a kernel compiled in the process and the same kernel loaded from numba's cache
# rounded differently (the default shot's frames 6-48 differed by 1e-16 .. 1e-15 between a fresh
# clone's first run and every later one); strict arithmetic costs nothing measurable here.
FASTMATH = False


def trail_shape(size: tuple[float, float], resolution: int) -> tuple[int, int]:
    """(rows, cols) of a wetness map with `resolution` texels on the surface's longer side."""
    return longer_side_shape(size, resolution)


@numba.njit(cache=True, parallel=True, error_model="numpy", fastmath=FASTMATH)
def stamp_capsules(
    wetness: np.ndarray, segments: np.ndarray, counts: np.ndarray, width: float, height: float, bands: int
) -> None:
    """Stamp capsules into `wetness` (rows, cols) in place.

    segments: float64 (n, capacity, 5) rows (x0, y0, x1, y1, a) in metres, of which the first
    counts[i] of droplet i are used; each droplet's segments chain end to start, the first
    starting where its disc was stamped whole (a zero-length segment). width, height: the
    surface size in metres. Rows are dealt to `bands` threads in interleaved stripes, so each
    texel has exactly one writer and the work stays balanced wherever the droplets are.
    """
    rows, cols = wetness.shape
    tw = width / cols
    th = height / rows
    texel = 0.5 * (tw + th)
    inv_texel = 1.0 / texel
    for band in numba.prange(bands):
        for i in range(segments.shape[0]):
            for k in range(counts[i]):
                x0, y0 = segments[i, k, 0], segments[i, k, 1]
                x1, y1, a = segments[i, k, 2], segments[i, k, 3], segments[i, k, 4]
                reach = a + 0.5 * texel  # coverage fades to zero half a texel outside the contact line
                sx = x1 - x0
                sy = y1 - y0
                length2 = sx * sx + sy * sy
                inv_length2 = 1.0 / length2 if length2 > 0.0 else 0.0
                # A droplet's segments chain (the first starts at its initial spot), so the disc
                # around (x0, y0) is already stamped, identically: only the half capsule ahead
                # of it is new, and its box is up to a third smaller than the whole capsule's.
                side_x = reach
                side_y = reach
                if length2 > 0.0:
                    inv_length = math.sqrt(inv_length2)
                    side_x = abs(sy) * inv_length * reach
                    side_y = abs(sx) * inv_length * reach
                x_lo = min(x0 - side_x, x1 - reach)
                x_hi = max(x0 + side_x, x1 + reach)
                y_lo = min(y0 - side_y, y1 - reach)
                y_hi = max(y0 + side_y, y1 + reach)
                # y runs up the slope, rows run down the image.
                r0 = max(0, int(math.floor((height - y_hi) / th)))
                r1 = min(rows - 1, int(math.floor((height - y_lo) / th)))
                c0 = max(0, int(math.floor(x_lo / tw)))
                c1 = min(cols - 1, int(math.floor(x_hi / tw)))
                for r in range(r0, r1 + 1):
                    if (r // STRIPE) % bands != band:
                        continue
                    qy = height - (r + 0.5) * th - y0
                    for c in range(c0, c1 + 1):
                        qx = (c + 0.5) * tw - x0
                        # Distance from the texel centre to the segment.
                        t = min(1.0, max(0.0, (qx * sx + qy * sy) * inv_length2))
                        ex = qx - t * sx
                        ey = qy - t * sy
                        # Branch-free (cheaper than testing first); max() keeps stamping order-independent.
                        cover = min(1.0, max(0.0, (a - math.sqrt(ex * ex + ey * ey)) * inv_texel + 0.5))
                        wetness[r, c] = max(wetness[r, c], cover)


# --- capsule emission, shared by every model ---------------------------------------------------


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def emit(segments: np.ndarray, i: int, k: int, x0: float, y0: float, x1: float, y1: float, a: float) -> None:
    """Row k of drop i's segments: the capsule from (x0, y0) to (x1, y1) of contact radius a."""
    segments[i, k, 0] = x0
    segments[i, k, 1] = y0
    segments[i, k, 2] = x1
    segments[i, k, 3] = y1
    segments[i, k, 4] = a


@numba.njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def close_segments(x, y, radius, alive, stamp_x, stamp_y, segments, segment_count) -> None:
    """The end-of-frame capsule of every live drop that moved since its last one (where a slot
    is left: the models keep the last one free for it)."""
    capacity = segments.shape[1]
    for i in range(x.shape[0]):
        if alive[i] and (x[i] != stamp_x[i] or y[i] != stamp_y[i]) and segment_count[i] < capacity:
            emit(segments, i, segment_count[i], stamp_x[i], stamp_y[i], x[i], y[i], radius[i])
            segment_count[i] += 1
            stamp_x[i] = x[i]
            stamp_y[i] = y[i]
