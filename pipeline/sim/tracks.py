"""Swept tracks (physical model, model.md 6): the wetness a sliding drop's contact line leaves, as wide
as its footprint across the heading, edges ragged where the pinning field (4.13) held the receding
line, and a film thinner towards the edges, so drying (4.11) takes the edges first. numpy + numba.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .sampling import sample_scalar
from .trail import FASTMATH, STRIPE

# Where the receding line is held (cos theta_r above the field's mean) the swept edge reaches further
# out, by this fraction of the half width per standard deviation of the field, within +-EDGE_Z_MAX
# standard deviations (a pinned line bows out by about its own defect's strength, never without bound).
EDGE_REACH = 0.2
EDGE_Z_MAX = 2.0
# A drying film thinner than this fraction of a fresh track's centre has broken up and is gone (4.11).
DRY_FLOOR = 0.05


@numba.njit(cache=True, parallel=True, error_model="numpy", fastmath=FASTMATH)
def stamp_tracks(
    wetness: np.ndarray, segments: np.ndarray, counts: np.ndarray, width: float, height: float, bands: int,
    cos_r: np.ndarray, cosr_mean: float, cosr_sd: float, edge_reach: float,
) -> None:
    """Stamp the tracks a contact line swept into `wetness` (rows, cols) in place (model.md 6).

    segments as in `stamp_capsules`, but column 4 is the track's half width across the heading (the
    footprint's, a / sqrt(elongation)). At each texel the local half width is that times
    1 + edge_reach * z, z = (cos_r(texel) - cosr_mean) / cosr_sd clipped to +-EDGE_Z_MAX: the swept
    edge reaches further where the receding line was held (edge_reach = 0: ruled edges). The film
    deposited is thinner towards the edge, sqrt(1 - (d / R)^2) of the centre's at distance d from
    the path, R = local half width + half a texel (so a track a texel wide still shows). Wetness
    keeps the maximum of all stamps: order-independent, one writer per texel (interleaved stripes).
    """
    rows, cols = wetness.shape
    tw = width / cols
    th = height / rows
    texel = 0.5 * (tw + th)
    use_field = edge_reach > 0.0
    inv_sd = 1.0 / cosr_sd
    for band in numba.prange(bands):
        for i in range(segments.shape[0]):
            for k in range(counts[i]):
                x0, y0 = segments[i, k, 0], segments[i, k, 1]
                x1, y1, half = segments[i, k, 2], segments[i, k, 3], segments[i, k, 4]
                reach = half * (1.0 + edge_reach * EDGE_Z_MAX) + 0.5 * texel
                sx = x1 - x0
                sy = y1 - y0
                length2 = sx * sx + sy * sy
                inv_length2 = 1.0 / length2 if length2 > 0.0 else 0.0
                # The whole capsule's box: the half width may change from one segment to the next.
                r0 = max(0, int(math.floor((height - (max(y0, y1) + reach)) / th)))
                r1 = min(rows - 1, int(math.floor((height - (min(y0, y1) - reach)) / th)))
                c0 = max(0, int(math.floor((min(x0, x1) - reach) / tw)))
                c1 = min(cols - 1, int(math.floor((max(x0, x1) + reach) / tw)))
                for r in range(r0, r1 + 1):
                    if (r // STRIPE) % bands != band:
                        continue
                    ty = height - (r + 0.5) * th
                    qy = ty - y0
                    for c in range(c0, c1 + 1):
                        tx = (c + 0.5) * tw
                        qx = tx - x0
                        t = min(1.0, max(0.0, (qx * sx + qy * sy) * inv_length2))
                        ex = qx - t * sx
                        ey = qy - t * sy
                        d2 = ex * ex + ey * ey
                        local = half
                        if use_field:
                            z = (sample_scalar(cos_r, tx / width, ty / height) - cosr_mean) * inv_sd
                            local = half * (1.0 + edge_reach * min(EDGE_Z_MAX, max(-EDGE_Z_MAX, z)))
                        edge = local + 0.5 * texel
                        film = math.sqrt(max(0.0, 1.0 - d2 / (edge * edge)))
                        wetness[r, c] = max(wetness[r, c], film)


def dry_floor(wetness: np.ndarray, floor: float = DRY_FLOOR) -> None:
    """Set wetness below `floor` to 0 in place: a film that thin has dried (4.11)."""
    wetness[wetness < np.float32(floor)] = 0.0
