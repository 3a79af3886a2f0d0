"""Procedural surface textures: seeded, tileable colour AND height (model.md section 2).

Each built-in returns a `Texture`: linear Rec.709 albedo and its own height field in metres, so
relief no longer has to come from luminance (mortar is recessed whether it is lighter or darker
than the bricks). Noise is OpenSimplex (the `opensimplex` package), made periodic by blending
four shifted copies, so every texture tiles: column 0 continues column W-1, row 0 continues row
H-1. The same seed gives the same arrays. numpy only; no Mitsuba here.

Image convention as in surface.py: row 0 is the top edge (v = 1), column 0 the left edge (u = 0).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import colour
import numpy as np
from opensimplex import OpenSimplex


@dataclass(frozen=True)
class Texture:
    albedo: np.ndarray
    """Linear RGB base colour, float32 (H, W, 3)."""
    height: np.ndarray
    """Height field in metres, float64 (H, W), mean zero."""


def _linear(srgb) -> np.ndarray:
    return colour.cctf_decoding(np.asarray(srgb, dtype=np.float64), function="sRGB")


def tileable_noise(rows: int, cols: int, scale: float, seed: int) -> np.ndarray:
    """OpenSimplex noise (rows, cols), float64, features about `scale` texels, periodic in both axes.

    N is sampled on [-W, W) x [-H, H); the result blends N(x, y), N(x - W, y), N(x, y - H) and
    N(x - W, y - H) with bilinear weights that hand over to the shifted copy at the far edge,
    normalised by the root of the summed squared weights so the variance stays even."""
    gen = OpenSimplex(int(seed) % (2**31))
    xs = np.arange(-cols, cols, dtype=np.float64) / scale
    ys = np.arange(-rows, rows, dtype=np.float64) / scale
    n = gen.noise2array(xs, ys)  # (2 rows, 2 cols)
    a, b = n[rows:, cols:], n[rows:, :cols]  # (x, y), (x - W, y)
    c, d = n[:rows, cols:], n[:rows, :cols]  # (x, y - H), (x - W, y - H)
    wx = (1.0 - np.arange(cols) / cols)[None, :]
    wy = (1.0 - np.arange(rows) / rows)[:, None]
    weights = (wx * wy, (1 - wx) * wy, wx * (1 - wy), (1 - wx) * (1 - wy))
    total = sum(w * q for w, q in zip(weights, (a, b, c, d)))
    return total / np.sqrt(sum(w * w for w in weights))


def fbm(rows: int, cols: int, scale: float, seed: int, octaves: int = 4, gain: float = 0.5) -> np.ndarray:
    """Fractal sum of tileable noise, roughly unit standard deviation."""
    total = np.zeros((rows, cols))
    amp = 1.0
    for k in range(octaves):
        s = scale / 2**k
        if s < 1.0:
            break
        total += amp * tileable_noise(rows, cols, s, seed * 7919 + k)
        amp *= gain
    return total / max(total.std(), 1e-12)


def _smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _uv_metres(rows: int, cols: int, size: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """x (metres from the left edge) and y (metres from the top edge) of every texel centre."""
    w, h = size
    x = (np.arange(cols) + 0.5) / cols * w
    y = (np.arange(rows) + 0.5) / rows * h
    return np.broadcast_to(x[None, :], (rows, cols)), np.broadcast_to(y[:, None], (rows, cols))


def _periodic_distance(x: np.ndarray, period: float) -> np.ndarray:
    """Distance from x to the nearest multiple of period."""
    r = np.mod(x, period)
    return np.minimum(r, period - r)


def _finish(albedo: np.ndarray, height: np.ndarray) -> Texture:
    return Texture(
        albedo=np.clip(albedo, 0.0, 1.0).astype(np.float32),
        height=(height - height.mean()).astype(np.float64),
    )


def _block_layout(rows, cols, size, across: float, course: float, rng, jitter: bool):
    """Running-bond blocks that tile: an integer number per course, an even number of courses.

    Returns (block id per texel, distance in metres from each texel to the nearest joint)."""
    w, h = size
    n_courses = max(2, 2 * round(h / course / 2))
    pitch_y = h / n_courses
    x, y = _uv_metres(rows, cols, size)
    course_idx = np.minimum((y / pitch_y).astype(np.int64), n_courses - 1)
    dist_y = _periodic_distance(y, pitch_y)
    ids = np.zeros((rows, cols), np.int64)
    dist_x = np.zeros((rows, cols))
    for k in range(n_courses):
        n_blocks = max(1, round(w / across))
        if jitter:  # irregular block widths that still fill the course exactly
            widths = rng.uniform(0.6, 1.4, n_blocks)
            edges = np.concatenate([[0.0], np.cumsum(widths) / widths.sum() * w])
        else:
            edges = np.arange(n_blocks + 1) * (w / n_blocks)
        shift = (0.5 * w / n_blocks) if k % 2 else 0.0
        shift += rng.uniform(0, w / n_blocks) if jitter else 0.0
        in_course = course_idx == k
        xs = np.mod(x[in_course] - shift, w)
        j = np.clip(np.searchsorted(edges, xs, side="right") - 1, 0, n_blocks - 1)
        ids[in_course] = k * 10_000 + j
        dist_x[in_course] = np.minimum(xs - edges[j], edges[j + 1] - xs)
        # The joint at x = 0 (mod w) wraps: seam-free because shift and edges repeat with period w.
    return ids, np.minimum(dist_x, dist_y)


def brick_wall(rows: int, cols: int, size: tuple[float, float], seed: int, bump_height: float) -> Texture:
    """Red bricks in running bond (215 x 65 mm, 10 mm joints) with RECESSED grey mortar.

    The mortar is darker than the bricks and `bump_height` metres lower; brick faces carry a
    little noise relief and vary in colour brick to brick."""
    rng = np.random.default_rng(seed)
    ids, dist = _block_layout(rows, cols, size, 0.225, 0.075, rng, jitter=False)
    joint = 0.005  # half the mortar joint, metres
    bevel = 0.0025  # brick edges round over this many metres
    brick = _smoothstep(joint, joint + bevel, dist)  # 0 in mortar, 1 on the brick face
    scale = cols / size[0]  # texels per metre
    grain = fbm(rows, cols, 0.004 * scale, seed + 1)
    blotch = fbm(rows, cols, 0.03 * scale, seed + 2, octaves=3)
    sand = fbm(rows, cols, 0.0015 * scale, seed + 3, octaves=2)

    uniq, inverse = np.unique(ids, return_inverse=True)
    tint = rng.normal(0.0, 1.0, (len(uniq), 3))[inverse.reshape(ids.shape)]
    base_brick = np.array([0.56, 0.25, 0.17])  # sRGB
    brick_srgb = (
        base_brick * (1 + 0.12 * tint[..., :1]) + 0.025 * tint + 0.03 * blotch[..., None] + 0.02 * grain[..., None]
    )
    mortar_srgb = np.array([0.36, 0.35, 0.33]) * (1 + 0.06 * sand[..., None])
    albedo = _linear(np.clip(mortar_srgb + (brick_srgb - mortar_srgb) * brick[..., None], 0, 1))
    face = 0.03 * grain + 0.05 * blotch  # fractions of bump_height on the brick faces
    mortar_relief = 0.05 * sand
    height = bump_height * (brick * (1.0 + face) + (1 - brick) * mortar_relief)
    return _finish(albedo, height)


def plaster(rows: int, cols: int, size: tuple[float, float], seed: int, bump_height: float) -> Texture:
    """Painted plaster: a light warm white, faint colour variation, fine low relief."""
    scale = cols / size[0]
    fine = fbm(rows, cols, 0.003 * scale, seed + 11, octaves=3)
    broad = fbm(rows, cols, 0.05 * scale, seed + 12, octaves=2)
    srgb = np.array([0.86, 0.84, 0.79]) * (1 + 0.015 * broad[..., None] + 0.01 * fine[..., None])
    height = bump_height * (0.04 * fine + 0.05 * broad)
    return _finish(_linear(np.clip(srgb, 0, 1)), height)


def stone(rows: int, cols: int, size: tuple[float, float], seed: int, bump_height: float) -> Texture:
    """Rough-faced stone blocks of irregular width in courses, joints recessed."""
    rng = np.random.default_rng(seed)
    ids, dist = _block_layout(rows, cols, size, 0.16, 0.09, rng, jitter=True)
    block = _smoothstep(0.003, 0.008, dist)
    scale = cols / size[0]
    rough = fbm(rows, cols, 0.02 * scale, seed + 21, octaves=5, gain=0.55)
    speck = fbm(rows, cols, 0.002 * scale, seed + 22, octaves=2)
    uniq, inverse = np.unique(ids, return_inverse=True)
    tint = rng.normal(0.0, 1.0, (len(uniq), 3))[inverse.reshape(ids.shape)]
    stone_srgb = (
        np.array([0.55, 0.52, 0.47]) * (1 + 0.1 * tint[..., :1]) + 0.015 * tint
        + 0.04 * rough[..., None] + 0.03 * speck[..., None]
    )
    joint_srgb = np.array([0.42, 0.41, 0.39]) * (1 + 0.05 * speck[..., None])
    albedo = _linear(np.clip(joint_srgb + (stone_srgb - joint_srgb) * block[..., None], 0, 1))
    height = bump_height * (block * (1.0 + 0.35 * rough + 0.04 * speck) + (1 - block) * 0.05 * speck)
    return _finish(albedo, height)


def patterned_glass(rows: int, cols: int, size: tuple[float, float], seed: int, bump_height: float) -> Texture:
    """Obscure glass: a very light, almost white base with a smooth regular pattern of lenses
    (about 8 mm apart, a whole number across and up so it tiles). `seed` shifts the pattern."""
    rng = np.random.default_rng(seed)
    w, h = size
    nx, ny = max(1, round(w / 0.008)), max(1, round(h / 0.008))
    x, y = _uv_metres(rows, cols, size)
    phase = rng.uniform(0, 2 * np.pi, 2)
    # Offset rows of round dimples: the product of cosines, squared smooth at the crests.
    pattern = np.cos(2 * np.pi * nx * x / w + phase[0]) * np.cos(2 * np.pi * ny * y / h + phase[1])
    height = bump_height * 0.5 * pattern
    srgb = np.array([0.93, 0.95, 0.95]) * (1 - 0.02 * (pattern[..., None] + 1) / 2)
    return _finish(_linear(srgb), height)


PROCEDURAL: dict[str, Callable[..., Texture]] = {
    "brick_wall": brick_wall,
    "plaster": plaster,
    "stone": stone,
    "patterned_glass": patterned_glass,
}
"""The procedural built-ins by name (config.BUILTIN_TEXTURES lists these too)."""
