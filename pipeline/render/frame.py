"""One simulation frame -> what it changes in the scene (model.md sections 5, 6), numpy only.

Droplet spheres (radius R = a / sin(theta), centre R cos(theta) below the surface), the caps'
shape state (contact radius, footprint centre, elongation, heading) and the
trail-driven surface maps: roughness = lerp(dry, wet, W) (dry from the surface's roughness map
when it has one), base colour darkened where wet (on porous ground darker and more saturated,
`porous_wet_albedo`), and the water film: a clear coat of strength
wet_coat * W over the dry material, thinning as the trail dries.
"""

from __future__ import annotations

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
    # What the cap mesh needs (scene.caps_positions); None (a FrameData built from spheres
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
    """pane: where the glass is wet, W (rows, cols), the blend weight of the wet glass; None elsewhere."""
    film_normals: np.ndarray | None = None
    """pane: encoded tangent-space normals (rows, cols, 3) of the water film's surface (pane_film_normals)."""


def resample_to(wetness: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Bilinear resample of a (rows, cols) map to `shape`, texel centres aligned (same uv)."""
    if wetness.shape == shape:
        return wetness
    rows, cols = shape
    fy, fx = wetness.shape[0] / rows, wetness.shape[1] / cols
    if fy == fx and fy.is_integer():  # the usual case (1024 -> 512): a block mean, 10x faster
        k = int(fy)
        total = np.zeros(shape, np.float32)
        for dy in range(k):
            for dx in range(k):
                total += wetness[dy::k, dx::k]
        return total / (k * k)
    return resample_bilinear(wetness, shape).astype(np.float32)


def frame_data(
    shot: Shot, surface: SurfaceMaps, droplets: dict[str, np.ndarray], wetness: np.ndarray
) -> FrameData:
    """Droplet spheres and surface maps of one simulation frame (model.md sections 5, 6)."""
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
    dry = shot.trail.dry_roughness
    dry_map = getattr(surface, "roughness", None)
    if dry_map is not None:
        dry = resample_to(np.asarray(dry_map, np.float32), wetness.shape)
    rough = roughness_map(wetness, dry, shot.trail.wet_roughness)
    coat = (shot.trail.wet_coat * np.clip(wetness, 0.0, 1.0)).astype(np.float32)
    wet_on_albedo = resample_to(np.clip(wetness, 0, 1).astype(np.float32), surface.albedo.shape[:2])
    if shot.trail.wet_model == "porous":
        albedo = np.asarray(surface.albedo, np.float32)
        wet_colour = porous_wet_albedo(albedo, shot.trail.pore_scattering)
        base = albedo + (wet_colour - albedo) * wet_on_albedo[..., None]
        # Under water the grains' own (white) reflection is index-matched away; what the base lobe
        # still sends back is light from inside, coloured like the ground: tint it where wet.
        spec_tint = np.clip(wetness, 0.0, 1.0).astype(np.float32)
    else:
        base = surface.albedo * (1.0 - shot.trail.wet_darkening * wet_on_albedo)[..., None]
        spec_tint = None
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
        spec_tint=spec_tint,
        **_pane_film(shot, wetness),
    )


def _pane_film(shot: Shot, wetness: np.ndarray) -> dict[str, np.ndarray]:
    if shot.surface.material != "pane" or shot.trail.pane_film <= 0:
        return {}
    w = np.clip(wetness, 0.0, 1.0).astype(np.float32)
    return {"film": w, "film_normals": pane_film_normals(w, shot.surface.size, shot.trail.pane_film)}


def pane_film_normals(wetness: np.ndarray, size: tuple[float, float], thickness: float) -> np.ndarray:
    """Encoded normals (n_ts + 1) / 2 of a water film of height thickness * W on a pane (model.md 2's
    tangent frame: +x = +u, +y = +v, row 0 = v = 1): thinner at a track's edges, so there its surface
    slopes and bends what the glass reflects."""
    h = thickness * np.asarray(wetness, np.float64)
    rows, cols = h.shape
    dh_dy_rows, dh_dx = np.gradient(h, size[1] / rows, size[0] / cols)
    dh_dy = -dh_dy_rows  # rows run down the surface (towards v = 0)
    n = np.stack([-dh_dx, -dh_dy, np.ones_like(h)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return ((n + 1.0) / 2.0).astype(np.float32)


def wet_pane_ior(glass_ior: float, water_ior: float = 1.333) -> float:
    """The index of a thin dielectric slab whose reflectance equals that of wet glass (air|water|glass|air,
    incoherent: R_aw + R_wg + R_ga, a thin film has no absorption) — its slab reflectance 2R / (1 + R)."""
    def fresnel0(n1: float, n2: float) -> float:
        return ((n2 - n1) / (n2 + n1)) ** 2

    total = fresnel0(1.0, water_ior) + fresnel0(water_ior, glass_ior) + fresnel0(glass_ior, 1.0)
    face = total / (2.0 - total)  # solve 2R / (1 + R) = total
    root = face**0.5
    return (1.0 + root) / (1.0 - root)


def roughness_map(wetness: np.ndarray, dry_roughness: float | np.ndarray, wet_roughness: float) -> np.ndarray:
    """Roughness = lerp(dry, wet, W) (model.md section 6), float32 like the wetness; `dry` a
    number or a map of the wetness's shape."""
    w = np.clip(wetness, 0.0, 1.0).astype(np.float32)
    return (dry_roughness + (wet_roughness - dry_roughness) * w).astype(np.float32)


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
