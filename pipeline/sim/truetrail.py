"""The trail on a chart that is not developable (model.md 1, 6): the capsules of `trail.stamp_capsules`
and the swept tracks of `tracks.stamp_tracks` at their true width. A stamp of true radius a is an
ellipse in chart metres; each segment is measured with the chart field's metric at its midpoint (first
order: J maps a chart difference to true metres), so a trail keeps its true width towards a pole.
The developable kinds keep the flat kernels. numba, no Mitsuba.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .sampling import sample_metric, sample_scalar
from .tracks import EDGE_Z_MAX
from .trail import FASTMATH, STRIPE


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _segment_box(jxx, jxy, jyy, x0, y0, x1, y1, reach, height, tw, th, rows, cols, ahead):
    """The texel box (r0, r1, c0, c1) of every chart point within true distance `reach` of the
    segment by the metric J: the ellipse |J d| <= reach spans reach |row of J^-1| along each axis.
    With `ahead`, of the half capsule ahead of the start only (the start's disc is the end of the
    drop's last segment, stamped already, as `trail.stamp_capsules` has it): up to a third smaller."""
    # (floored at 1e-3: a degenerate texel of a chart stamps a bounded box, not the whole map)
    ax = max(abs(jxx), 1e-3)
    ay = max(abs(jyy), 1e-3)
    ex = reach * math.sqrt(1.0 + (jxy / ay) ** 2) / ax
    ey = reach / ay
    side_x, side_y = ex, ey  # the start's: its whole ellipse
    tx = jxx * (x1 - x0) + jxy * (y1 - y0)  # the segment in true metres
    ty = jyy * (y1 - y0)
    length = math.sqrt(tx * tx + ty * ty)
    if ahead and length > 0.0:
        # The start's side: reach along the true normal (-ty, tx) / length, taken back into the chart by J^-1.
        nx = -ty * reach / length
        ny = tx * reach / length
        side_y = abs(ny / ay)
        side_x = min(abs((nx - jxy * ny / ay) / ax), ex)
    r0 = max(0, int(math.floor((height - max(y0 + side_y, y1 + ey)) / th)))
    r1 = min(rows - 1, int(math.floor((height - min(y0 - side_y, y1 - ey)) / th)))
    c0 = max(0, int(math.floor(min(x0 - side_x, x1 - ex) / tw)))
    c1 = min(cols - 1, int(math.floor(max(x0 + side_x, x1 + ex) / tw)))
    return r0, r1, c0, c1


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _true_distance2(qx, qy, sx, sy, jxx, jxy, jyy) -> float:
    """Squared true distance from chart offset (qx, qy) (from the segment's start) to the segment
    (sx, sy), both mapped by J."""
    px = jxx * qx + jxy * qy
    py = jyy * qy
    tx = jxx * sx + jxy * sy
    ty = jyy * sy
    length2 = tx * tx + ty * ty
    # The nearest point's parameter along the segment, clamped to [0, 1]: the division only where
    # it falls inside (the same t as clamping the quotient; with no length, dot is 0 and t is 0).
    dot = px * tx + py * ty
    t = 0.0 if dot <= 0.0 else (1.0 if dot >= length2 else dot / length2)
    ex = px - t * tx
    ey = py - t * ty
    return ex * ex + ey * ey


# Columns of `_capsule_boxes`' rows: the metric at the segment's midpoint, the true texel there and
# the texel box (r0, r1, c0, c1) the capsule can reach.
BOX_FIELDS = 8


@numba.njit(cache=True, parallel=True, error_model="numpy", fastmath=FASTMATH)
def _capsule_boxes(segments: np.ndarray, counts: np.ndarray, first: np.ndarray, width: float, height: float,
                   rows: int, cols: int, field: np.ndarray, widen: float = 1.0, ahead: bool = False) -> np.ndarray:
    """Per segment (drop i's k-th at row first[i] + k): the metric at its midpoint, the true texel
    there and its texel box (all a stamp of true radius column 4 x `widen` can reach, plus half a
    true texel; with `ahead` ahead of its start only, `_segment_box`), once, for every band of
    `stamp_capsules_true` or `stamp_tracks_true` to read."""
    tw = width / cols
    th = height / rows
    boxes = np.empty((first[-1], BOX_FIELDS))
    for i in numba.prange(segments.shape[0]):
        for k in range(counts[i]):
            x0, y0 = segments[i, k, 0], segments[i, k, 1]
            x1, y1, a = segments[i, k, 2], segments[i, k, 3], segments[i, k, 4]
            jxx, jxy, jyy, _, _ = sample_metric(field, 0.5 * (x0 + x1) / width, 0.5 * (y0 + y1) / height)
            texel = 0.5 * (tw * abs(jxx) + th * abs(jyy))
            r0, r1, c0, c1 = _segment_box(jxx, jxy, jyy, x0, y0, x1, y1, a * widen + 0.5 * texel, height, tw,
                                          th, rows, cols, ahead)
            j = first[i] + k
            boxes[j, 0], boxes[j, 1], boxes[j, 2], boxes[j, 3] = jxx, jxy, jyy, texel
            boxes[j, 4], boxes[j, 5], boxes[j, 6], boxes[j, 7] = r0, r1, c0, c1
    return boxes


def stamp_capsules_true(wetness: np.ndarray, segments: np.ndarray, counts: np.ndarray, width: float,
                        height: float, bands: int, field: np.ndarray) -> None:
    """`trail.stamp_capsules` with true distances: a texel is covered where its true distance to the
    segment is under a (fading over one true texel, the mean of its two true sides at the
    segment's midpoint). field: the chart field (`simulation.chart_field`, the metric at 10-12)."""
    first = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=first[1:])
    boxes = _capsule_boxes(segments, counts, first, width, height, wetness.shape[0], wetness.shape[1], field,
                           ahead=True)
    _stamp_true_boxes(wetness, segments, counts, first, boxes, width, height, bands)


@numba.njit(cache=True, parallel=True, error_model="numpy", fastmath=FASTMATH)
def _stamp_true_boxes(wetness: np.ndarray, segments: np.ndarray, counts: np.ndarray, first: np.ndarray,
                      boxes: np.ndarray, width: float, height: float, bands: int) -> None:
    """The stamping of `stamp_capsules_true`, each segment's metric and box from `_capsule_boxes`."""
    rows, cols = wetness.shape
    tw = width / cols
    th = height / rows
    for band in numba.prange(bands):
        for i in range(segments.shape[0]):
            for k in range(counts[i]):
                x0, y0 = segments[i, k, 0], segments[i, k, 1]
                x1, y1, a = segments[i, k, 2], segments[i, k, 3], segments[i, k, 4]
                j = first[i] + k
                jxx, jxy, jyy, texel = boxes[j, 0], boxes[j, 1], boxes[j, 2], boxes[j, 3]
                r0, r1, c0, c1 = int(boxes[j, 4]), int(boxes[j, 5]), int(boxes[j, 6]), int(boxes[j, 7])
                inv_texel = 1.0 / texel
                sx = x1 - x0
                sy = y1 - y0
                for r in range(r0, r1 + 1):
                    if (r // STRIPE) % bands != band:
                        continue
                    qy = height - (r + 0.5) * th - y0
                    for c in range(c0, c1 + 1):
                        qx = (c + 0.5) * tw - x0
                        d = math.sqrt(_true_distance2(qx, qy, sx, sy, jxx, jxy, jyy))
                        cover = min(1.0, max(0.0, (a - d) * inv_texel + 0.5))
                        wetness[r, c] = max(wetness[r, c], cover)


def stamp_tracks_true(
    wetness: np.ndarray, segments: np.ndarray, counts: np.ndarray, width: float, height: float, bands: int,
    cos_r: np.ndarray, cosr_mean: float, cosr_sd: float, edge_reach: float, field: np.ndarray,
) -> None:
    """`tracks.stamp_tracks` with true distances (column 4 the track's true half width): the film
    sqrt(1 - (d / R)^2) at true distance d from the path, R = local half width + half a true texel."""
    first = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=first[1:])
    boxes = _capsule_boxes(segments, counts, first, width, height, wetness.shape[0], wetness.shape[1], field,
                           1.0 + edge_reach * EDGE_Z_MAX)
    _stamp_track_boxes(wetness, segments, counts, first, boxes, width, height, bands, cos_r, cosr_mean, cosr_sd,
                       edge_reach)


@numba.njit(cache=True, parallel=True, error_model="numpy", fastmath=FASTMATH)
def _stamp_track_boxes(
    wetness: np.ndarray, segments: np.ndarray, counts: np.ndarray, first: np.ndarray, boxes: np.ndarray,
    width: float, height: float, bands: int, cos_r: np.ndarray, cosr_mean: float, cosr_sd: float, edge_reach: float,
) -> None:
    """The stamping of `stamp_tracks_true`, each segment's metric and box from `_capsule_boxes`."""
    rows, cols = wetness.shape
    tw = width / cols
    th = height / rows
    use_field = edge_reach > 0.0
    inv_sd = 1.0 / cosr_sd
    for band in numba.prange(bands):
        for i in range(segments.shape[0]):
            for k in range(counts[i]):
                x0, y0 = segments[i, k, 0], segments[i, k, 1]
                x1, y1, half = segments[i, k, 2], segments[i, k, 3], segments[i, k, 4]
                j = first[i] + k
                jxx, jxy, jyy, texel = boxes[j, 0], boxes[j, 1], boxes[j, 2], boxes[j, 3]
                r0, r1, c0, c1 = int(boxes[j, 4]), int(boxes[j, 5]), int(boxes[j, 6]), int(boxes[j, 7])
                sx = x1 - x0
                sy = y1 - y0
                for r in range(r0, r1 + 1):
                    if (r // STRIPE) % bands != band:
                        continue
                    ty = height - (r + 0.5) * th
                    qy = ty - y0
                    for c in range(c0, c1 + 1):
                        tx = (c + 0.5) * tw
                        d2 = _true_distance2(tx - x0, qy, sx, sy, jxx, jxy, jyy)
                        local = half
                        if use_field:
                            z = (sample_scalar(cos_r, tx / width, ty / height) - cosr_mean) * inv_sd
                            local = half * (1.0 + edge_reach * min(EDGE_Z_MAX, max(-EDGE_Z_MAX, z)))
                        edge = local + 0.5 * texel
                        film = math.sqrt(max(0.0, 1.0 - d2 / (edge * edge)))
                        wetness[r, c] = max(wetness[r, c], film)
