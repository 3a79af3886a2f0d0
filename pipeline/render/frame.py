"""One simulation frame -> what it changes in the scene (model.md sections 5, 6), numpy only.

Droplet spheres (radius R = a / sin(theta), centre R cos(theta) below the surface), the caps'
shape state (contact radius, footprint centre, elongation, heading) and the frame's wetness W,
the one map that changes. The surface's dry and fully wet material (`WetMaterial`: base colour,
roughness, the water film's clear coat, the porous tint) are fixed for a shot; the render mixes
them by W where it looks them up (`render/wetmix.py`), so a frame uploads W alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Shot
from ..geometry import centre_depth, sphere_radius, surface_frame
from ..io.simframes import SurfaceMaps


@dataclass(frozen=True)
class FrameData:
    """What one frame changes in the scene: droplet spheres and the wetness."""

    centres: np.ndarray
    """Sphere centres (n, 3), world metres, of the droplets on the surface this frame."""
    radii: np.ndarray
    """Sphere radii R (n,), metres."""
    wetness: np.ndarray | None = None
    """The trail's wetness W (rows, cols), float32, as the simulation wrote it (the render clips it to
    [0, 1]), our row convention (row 0 = v = 1)."""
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
    film: np.ndarray | None = None
    """pane: where the glass is wet, W (rows, cols), the blend weight of the wet glass; None elsewhere."""
    film_normals: np.ndarray | None = None
    """pane: encoded tangent-space normals (rows, cols, 3) of the water film's surface (pane_film_normals)."""


@dataclass(frozen=True)
class WetMaterial:
    """An opaque surface's material dry (W = 0) and fully wet (W = 1), model.md 6; the render takes
    lerp(dry, wet, W) of each per lookup. Maps in our row convention."""

    dry_color: np.ndarray
    """Linear base colour (rows, cols, 3): the albedo."""
    wet_color: np.ndarray
    """Linear base colour where fully wet (the albedo's shape): `porous_wet_albedo` on porous ground
    (darker and more saturated), else the albedo x (1 - wet_darkening)."""
    dry_roughness: float | np.ndarray
    """The surface's roughness map (rows, cols) when it has one, else trail.dry_roughness."""
    wet_roughness: float
    wet_coat: float
    """The water film's clear-coat strength where fully wet (0: no coat)."""
    tinted: bool
    """Porous ground: the base specular is tinted by the base colour as W (under water the grains' own
    white reflection is index-matched away; what the base lobe sends back is light from inside)."""


def wet_material(shot: Shot, surface: SurfaceMaps) -> WetMaterial:
    """The shot's dry and fully wet surface material (model.md 6)."""
    trail = shot.trail
    albedo = np.asarray(surface.albedo, np.float32)
    if trail.wet_model == "porous":
        wet = porous_wet_albedo(albedo, trail.pore_scattering)
    else:
        wet = (albedo * np.float32(1.0 - trail.wet_darkening)).astype(np.float32)
    rough = getattr(surface, "roughness", None)
    return WetMaterial(
        dry_color=albedo,
        wet_color=wet,
        dry_roughness=trail.dry_roughness if rough is None else np.asarray(rough, np.float32),
        wet_roughness=trail.wet_roughness,
        wet_coat=trail.wet_coat,
        tinted=trail.wet_model == "porous",
    )


def frame_data(shot: Shot, surface: SurfaceMaps, droplets: dict[str, np.ndarray], wetness: np.ndarray) -> FrameData:
    """Droplet spheres and the wetness of one simulation frame (model.md sections 5, 6)."""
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
    return FrameData(
        centres=centres,
        radii=sphere_radius(a, theta),
        wetness=np.asarray(wetness, np.float32),
        contact_radii=a,
        feet=position,
        elongation=elongation,
        heading=heading,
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
