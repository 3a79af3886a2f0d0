"""One simulation frame -> what it changes in the scene (model.md sections 5, 6), numpy only.

Droplet spheres (radius R = a / sin(theta), centre R cos(theta) below the surface), the caps'
shape state (contact radius, footprint centre, elongation, heading) and the
trail-driven surface maps: roughness = lerp(dry, wet, W) (dry from the surface's roughness map
when it has one), base colour darkened where wet (on porous ground darker and more saturated,
`porous_wet_albedo`), and the water film: a clear coat of strength
wet_coat * W over the dry material, thinning as the trail dries.
"""

from __future__ import annotations

import sys
import threading
from dataclasses import dataclass

import numpy as np

from ..config import Shot
from ..geometry import centre_depth, sphere_radius, surface_frame
from ..io.simframes import SurfaceMaps
from ..texels import resample_bilinear


@dataclass(frozen=True)
class FrameData:
    """What one frame changes in the scene: droplet spheres and the trail-driven maps."""

    centres: np.ndarray
    """Sphere centres (n, 3), world metres, of the droplets on the surface this frame."""
    radii: np.ndarray
    """Sphere radii R (n,), metres."""
    roughness: np.ndarray
    """Roughness map (rows, cols), our row convention (row 0 = v = 1)."""
    base_color: np.ndarray
    """Linear base colour (rows, cols, 3) after wet darkening, our row convention."""
    coat: np.ndarray | None = None
    """Clear-coat (water film) strength wet_coat * W (rows, cols) like the wetness; our row convention."""
    # What the cap mesh needs (geometries.caps.caps_positions); None (a FrameData built from spheres
    # alone) means round caps derived from centres and radii with the shot's contact angle.
    contact_radii: np.ndarray | None = None
    """Contact radius a (n,), metres."""
    feet: np.ndarray | None = None
    """Footprint centres (n, 3) on the surface, world metres (the table's `position`)."""
    elongation: np.ndarray | None = None
    """Footprint length along the heading over its width (n,), >= 1; 1 = round."""
    heading: np.ndarray | None = None
    """Unit footprint axis (n, 3), world, tangent to the surface."""
    spec_tint: np.ndarray | None = None
    """porous ground: the base specular's tint by the base colour, W (rows, cols); None elsewhere."""
    film: np.ndarray | None = None
    """pane: the water film (rows, cols, 3) = (coverage, dh/du, dh/dv) the wetglass BSDF reads
    (pane_film_map); None elsewhere."""


def resample_to(wetness: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Bilinear resample of a (rows, cols) map to `shape`, texel centres aligned (same uv)."""
    if wetness.shape == shape:
        return wetness
    return resample_rows(wetness, shape, np.arange(shape[0]))


def _block_factor(source: tuple[int, ...], shape: tuple[int, int]) -> int | None:
    """k when `shape` is `source` shrunk k times on both sides (resampled as a block mean of k x k
    texels), else None (bilinear)."""
    fy, fx = source[0] / shape[0], source[1] / shape[1]
    if fy == fx and fy.is_integer():  # the usual case (1024 -> 512): a block mean, 10x faster
        return int(fy)
    return None


def resample_rows(
    wetness: np.ndarray, shape: tuple[int, int], rows_out: np.ndarray, cols_out: slice = slice(None)
) -> np.ndarray:
    """Rows `rows_out` (and columns `cols_out`) of `resample_to(wetness, shape)`, computed alone:
    the same arithmetic on the same texels, so the same bytes."""
    k = _block_factor(wetness.shape, shape)
    if k is not None:
        out_cols = np.arange(shape[1])[cols_out]
        total = np.zeros((len(rows_out), len(out_cols)), np.float32)
        for dy in range(k):
            for dx in range(k):
                total += wetness[(rows_out * k + dy)[:, None], out_cols * k + dx]
        return total / (k * k)
    return resample_bilinear(wetness, shape, rows_out, cols_out).astype(np.float32)


def _source_span(source: int, size: int) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi): the source texels (along one axis) each output texel of `resample_to` reads."""
    if source == size:
        i = np.arange(size)
        return i, i
    f = source / size
    if float(f).is_integer():
        lo = np.arange(size) * int(f)
        return lo, lo + int(f) - 1
    y = np.clip((np.arange(size) + 0.5) / size * source - 0.5, 0, source - 1)
    lo = y.astype(np.int64)
    return lo, np.minimum(lo + 1, source - 1)


def wet_base_color(
    trail, albedo: np.ndarray, wet_on_albedo: np.ndarray, wet_colour: np.ndarray | None = None
) -> np.ndarray:
    """The base colour where wet (model.md 6), per texel (so any tile of it alone gives the same
    bytes): `trail.wet_model = "porous"` blends towards `porous_wet_albedo` by W (`wet_colour`:
    that colour for these texels, when already known), darker and more saturated; `"film"`
    darkens, albedo (rows, cols, 3) x (1 - d W)."""
    if trail.wet_model == "porous":
        albedo = np.asarray(albedo, np.float32)
        if wet_colour is None:
            wet_colour = porous_wet_albedo(albedo, trail.pore_scattering)
        return albedo + (wet_colour - albedo) * wet_on_albedo[..., None]
    return albedo * (1.0 - trail.wet_darkening * wet_on_albedo)[..., None]


# The trail maps are recomputed in tiles of this many texels a side (where the wetness changed).
BASE_TILE = 64


class TrailMapsCache:
    """The trail-driven maps (roughness, wet base colour, coat) of frame after frame, recomputing
    only the tiles whose wetness changed: a trail grows by a few strokes a frame, and these maps
    (the base colour at the albedo's resolution above all) were the largest per-frame cost
    outside `mi.render`. Byte for byte what `trail_maps` gives, in any order of frames;
    thread-safe.

    Results live in buffers kept in Mitsuba's row order (a result is a flipped view of one, so
    `plugins.to_mitsuba_rows` needs no copy). A buffer is patched in place only once nothing
    outside the cache refers to it any more (the frame it held is done with); while every buffer
    is still referenced (a renderer holds the current frame while staging the next, an output
    may hold a neighbour), a new one is made from the latest: a result never changes under its
    holder."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._key: tuple | None = None
        self._dry: float | np.ndarray = 0.0
        self._wet_colour: np.ndarray | None = None
        """porous ground: `porous_wet_albedo` of the whole albedo, made once (per texel, so a tile
        of it is what the tile alone would give)."""
        self._buffers: list[tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]] = []
        """(wetness it holds, flipped (roughness, base, coat)), the latest last."""

    def __call__(self, shot: Shot, surface: SurfaceMaps, wetness: np.ndarray) -> tuple[np.ndarray, ...]:
        trail = shot.trail
        key = (id(surface), surface.albedo.shape, wetness.shape, trail.dry_roughness, trail.wet_roughness,
               trail.wet_darkening, trail.wet_coat, trail.wet_model, trail.pore_scattering)
        with self._lock:
            if self._key != key or not self._buffers:
                self._key, self._dry = key, dry_roughness(shot, surface, wetness.shape)
                self._wet_colour = (
                    porous_wet_albedo(np.asarray(surface.albedo, np.float32), trail.pore_scattering)
                    if trail.wet_model == "porous" else None
                )
                flipped = tuple(np.ascontiguousarray(m[::-1]) for m in trail_maps(shot, surface, wetness, self._dry))
                self._buffers = [(wetness.copy(), flipped)]
                return tuple(m[::-1] for m in flipped)
            free = [i for i, b in enumerate(self._buffers[:-1]) if _unreferenced(b[1])]
            if free:  # patch a buffer nobody holds from the wetness it holds
                held, flipped = self._buffers.pop(free[0])
            else:  # all held: a new buffer from the latest
                latest_wetness, latest = self._buffers[-1]
                held, flipped = latest_wetness.copy(), tuple(m.copy() for m in latest)
                self._buffers = self._buffers[-MAPS_BUFFERS + 1 :]
            self._patch(shot, surface, wetness, held, flipped)
            np.copyto(held, wetness)
            self._buffers.append((held, flipped))
            return tuple(m[::-1] for m in flipped)

    def _patch(self, shot, surface, wetness, held, flipped) -> None:
        trail = shot.trail
        changed = wetness != held
        rough, base, coat = (m[::-1] for m in flipped)
        for rows, cols in _dirty_tiles(changed, wetness.shape):
            w = wetness[rows, cols]
            dry = self._dry if np.isscalar(self._dry) else self._dry[rows, cols]
            rough[rows, cols] = roughness_map(w, dry, trail.wet_roughness)
            coat[rows, cols] = coat_map(w, trail.wet_coat)
        shape = surface.albedo.shape[:2]
        tiles = _dirty_tiles(changed, shape)
        wet = np.clip(wetness, 0, 1).astype(np.float32) if tiles else wetness
        for rows, cols in tiles:
            part = wet[rows, cols] if wet.shape == shape else resample_rows(
                wet, shape, np.arange(rows.start, rows.stop), cols
            )
            colour = None if self._wet_colour is None else self._wet_colour[rows, cols]
            base[rows, cols] = wet_base_color(trail, surface.albedo[rows, cols], part, colour)


# Buffers the trail-maps cache keeps at most (two serve a renderer: the current frame and the next).
MAPS_BUFFERS = 3


def _unreferenced(arrays: tuple[np.ndarray, ...]) -> bool:
    """Nothing but the cache refers to these arrays: no result view of them is alive (CPython
    counts: the cache's tuple and this call's argument)."""
    return all(sys.getrefcount(a) <= 3 for a in arrays)


def dry_roughness(shot: Shot, surface: SurfaceMaps, shape: tuple[int, int]) -> float | np.ndarray:
    """The dry roughness: the surface's roughness map resampled to the wetness's `shape` when it
    has one, else the shot's trail.dry_roughness."""
    dry_map = getattr(surface, "roughness", None)
    if dry_map is None:
        return shot.trail.dry_roughness
    return resample_to(np.asarray(dry_map, np.float32), shape)


def coat_map(wetness: np.ndarray, wet_coat: float) -> np.ndarray:
    """The water film's clear-coat strength wet_coat x W (model.md 6), float32."""
    return (wet_coat * np.clip(wetness, 0.0, 1.0)).astype(np.float32)


def trail_maps(
    shot: Shot, surface: SurfaceMaps, wetness: np.ndarray, dry: float | np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(roughness, wet base colour, coat) of a wetness map, our row convention (model.md 6)."""
    dry = dry_roughness(shot, surface, wetness.shape) if dry is None else dry
    rough = roughness_map(wetness, dry, shot.trail.wet_roughness)
    coat = coat_map(wetness, shot.trail.wet_coat)
    wet = np.clip(wetness, 0, 1).astype(np.float32)
    base = wet_base_color(shot.trail, surface.albedo, resample_to(wet, surface.albedo.shape[:2]))
    return rough, base, coat


def _dirty_tiles(changed: np.ndarray, shape: tuple[int, int], tile: int = BASE_TILE) -> list[tuple[slice, slice]]:
    """Tiles (row slice, column slice) of an output of `shape` resampled from a map the size of
    `changed` that read a texel flagged in `changed`."""
    ys, xs = np.nonzero(changed)
    if len(ys) == 0:
        return []
    grid = np.zeros((-(-shape[0] // tile), -(-shape[1] // tile)), bool)
    (rlo, rhi), (clo, chi) = _source_span(changed.shape[0], shape[0]), _source_span(changed.shape[1], shape[1])
    # The output texels that read source texel i along an axis: lo <= i <= hi, a run of them.
    first_r, last_r = np.searchsorted(rhi, ys, "left") // tile, (np.searchsorted(rlo, ys, "right") - 1) // tile
    first_c, last_c = np.searchsorted(chi, xs, "left") // tile, (np.searchsorted(clo, xs, "right") - 1) // tile
    for dr in range(int((last_r - first_r).max()) + 1):
        for dc in range(int((last_c - first_c).max()) + 1):
            grid[np.minimum(first_r + dr, last_r), np.minimum(first_c + dc, last_c)] = True
    return [
        (slice(r * tile, min((r + 1) * tile, shape[0])), slice(c * tile, min((c + 1) * tile, shape[1])))
        for r, c in zip(*np.nonzero(grid))
    ]


def frame_data(
    shot: Shot, surface: SurfaceMaps, droplets: dict[str, np.ndarray], wetness: np.ndarray,
    maps_cache: TrailMapsCache | None = None,
) -> FrameData:
    """Droplet spheres and surface maps of one simulation frame (model.md sections 5, 6);
    `maps_cache`: reuse the map tiles whose wetness did not change (a renderer's frames)."""
    alive = np.asarray(droplets["alive"], dtype=bool)
    a = np.asarray(droplets["radius"], dtype=np.float64)[alive]
    theta = shot.droplets.contact_angle
    normal = np.asarray(surface_frame(shot.surface.tilt)[2], dtype=np.float64)
    position = np.asarray(droplets["position"], dtype=np.float64)[alive].reshape(-1, 3)
    centres = position - centre_depth(a, theta)[:, None] * normal
    # Shape state (model.md 7), written only by models that have it: round drops otherwise.
    n = len(a)
    elongation = np.ones(n)
    if "elongation" in droplets:
        elongation = np.maximum(np.asarray(droplets["elongation"], dtype=np.float64)[alive], 1.0)
    heading = np.tile(np.asarray(surface_frame(shot.surface.tilt)[0], dtype=np.float64), (n, 1))
    if "heading" in droplets:
        heading = np.asarray(droplets["heading"], dtype=np.float64)[alive].reshape(-1, 3)
    rough, base, coat = trail_maps(shot, surface, wetness) if maps_cache is None else maps_cache(shot, surface, wetness)
    return FrameData(
        centres=centres,
        radii=sphere_radius(a, theta),
        roughness=rough,
        base_color=base,
        coat=coat,
        contact_radii=a,
        feet=position,
        elongation=elongation,
        heading=heading,
        # Under water the grains' own (white) reflection is index-matched away; what the base lobe
        # still sends back is light from inside, coloured like the ground: tint it where wet.
        spec_tint=np.clip(wetness, 0.0, 1.0).astype(np.float32) if shot.trail.wet_model == "porous" else None,
        film=_pane_film(shot, surface, wetness),
    )


def roughness_map(wetness: np.ndarray, dry_roughness: float | np.ndarray, wet_roughness: float) -> np.ndarray:
    """Roughness = lerp(dry, wet, W) (model.md section 6), float32 like the wetness; `dry` a
    number or a map of the wetness's shape."""
    w = np.clip(wetness, 0.0, 1.0).astype(np.float32)
    return (dry_roughness + (wet_roughness - dry_roughness) * w).astype(np.float32)


def _pane_film(shot: Shot, surface: SurfaceMaps, wetness: np.ndarray) -> np.ndarray | None:
    if shot.surface.material != "pane" or shot.trail.pane_film <= 0:
        return None
    field = getattr(surface, "wettability", None)
    if field is not None:
        field = resample_to(np.asarray(field, np.float32), wetness.shape)
    film = residue_film(wetness, field, shot.trail.pane_breakup)
    return pane_film_map(film, shot.surface.size, shot.trail.pane_film)


# A film thinner than this fraction of a fresh track's centre covers its texel only in part (the
# simulation's drying floor, model.md 4.11, is 5%): the coverage ramps to zero below it.
FILM_COVER = 0.05
# The covered fraction of a broken film falls as the square of the water left, (W / breakup)^2: the
# film draws back faster than it evaporates, so its deposits stand higher as they shrink (beads
# about five film thicknesses tall at the drying floor) before they go.
BREAKUP_EXPONENT = 2.0
# Covered fractions are kept within this of 0 and 1, where the normal quantile is infinite.
_PHI_EPS = 1e-9


def residue_film(wetness: np.ndarray, wettability: np.ndarray | None, breakup: float) -> np.ndarray:
    """The film's thickness over a fresh track's centre (rows, cols), float64 (model.md 6, residue).

    At or above `breakup` the film is even, W. Thinner, it breaks up and draws back onto the most
    wettable ground, where the receding contact line holds: z = (cos theta_r - mean) / sd of the
    simulation's pinning field (4.13, the same field the drops feel), resampled to the wetness map.
    It covers the fraction phi = (W / breakup)^2 of the ground, the spots with z > z* = Phi^-1(1 - phi)
    (the field is Gaussian of unit variance), as deposits of thickness W (z - z*) / E[(Z - z*)+],
    so the water per area is kept in the mean: E[(Z - z*)+] = pdf(z*) - z* phi. As W dries to the
    floor the deposits shrink onto the strongest spots and then go. Without a field or with
    breakup = 0 the film stays even."""
    w = np.clip(np.asarray(wetness, np.float64), 0.0, 1.0)
    if wettability is None or breakup <= 0:
        return w
    from scipy.special import ndtri

    thin = (w > 0) & (w < breakup)
    if not thin.any():
        return w
    wt = w[thin]
    phi = np.clip((wt / breakup) ** BREAKUP_EXPONENT, _PHI_EPS, 1.0 - _PHI_EPS)
    z_star = ndtri(1.0 - phi)
    excess = np.exp(-0.5 * z_star * z_star) / np.sqrt(2.0 * np.pi) - z_star * phi
    out = w.copy()
    out[thin] = wt * np.maximum(np.asarray(wettability, np.float64)[thin] - z_star, 0.0) / excess
    return out


def pane_film_map(film: np.ndarray, size: tuple[float, float], thickness: float) -> np.ndarray:
    """(coverage, dh/du, dh/dv) (rows, cols, 3) float32 of a water film of height thickness x `film`
    on a pane (model.md 2's tangent frame: +u, +v, row 0 = v = 1): coverage min(1, film / FILM_COVER),
    the slopes in metres per metre (what render/wetglass.py tilts the film's top by)."""
    h = thickness * np.asarray(film, np.float64)
    rows, cols = h.shape
    dh_dy_rows, dh_dx = np.gradient(h, size[1] / rows, size[0] / cols)
    cover = np.clip(np.asarray(film, np.float64) / FILM_COVER, 0.0, 1.0)
    # Rows run down the surface (towards v = 0): the slope along +v is minus the slope along rows.
    return np.stack([cover, dh_dx, -dh_dy_rows], axis=-1).astype(np.float32)


# Water's hemispherical (diffuse) reflectance from outside, and from inside by Lekner & Dorf's
# r_i = 1 - (1 - r_e) / n^2 for n = 1.333: most light scattered up from under a film beyond the
# critical angle (48.6 deg) is totally reflected back down onto the ground.
WATER_DIFFUSE_REFLECTANCE = 0.066
WATER_INTERNAL_REFLECTANCE = 1.0 - (1.0 - WATER_DIFFUSE_REFLECTANCE) / 1.333**2


def porous_wet_albedo(albedo: np.ndarray, pore_scattering: float) -> np.ndarray:
    """The base colour of fully wet porous ground (brick, stone, soil), per channel, float32.

    Two causes, both darkening dark channels more than bright ones, so wet ground is darker and
    more saturated (Jensen, Legakis & Dorsey 1999): (1) water in the pores lowers the grains' index
    contrast, so they scatter less: the dry albedo is inverted to a single-scattering albedo of a
    semi-infinite isotropic medium, a = (1 - s) / (1 + s), s = sqrt(1 - omega), its scattering scaled
    by `pore_scattering` at the same absorption, and turned back; (2) the film over the ground traps
    light by total internal reflection (Lekner & Dorf 1988): a (1 - r_i) / (1 - a r_i). The film's
    own outer reflection is the clear coat's (the sheen), not part of this colour."""
    a = np.clip(np.asarray(albedo, np.float64), 0.0, 0.999)
    s = (1.0 - a) / (1.0 + a)
    omega = 1.0 - s * s
    absorb_over_scatter = (1.0 - omega) / np.maximum(omega, 1e-12)
    omega_wet = 1.0 / (1.0 + absorb_over_scatter / pore_scattering)
    s_wet = np.sqrt(1.0 - omega_wet)
    a_pores = (1.0 - s_wet) / (1.0 + s_wet)
    r = WATER_INTERNAL_REFLECTANCE
    return (a_pores * (1.0 - r) / (1.0 - a_pores * r)).astype(np.float32)
