"""One simulation frame -> what it changes in the scene (model.md sections 5, 6), numpy only.

Droplet spheres (radius R = a / sin(theta), centre R cos(theta) below the surface), the caps'
shape state (contact radius, footprint centre, elongation, heading) and the
trail-driven surface maps: roughness = lerp(dry, wet, W) (dry from the surface's roughness map
when it has one), base colour darkened where wet, and the water film: a clear coat of strength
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
    base = surface.albedo * (1.0 - shot.trail.wet_darkening * wet_on_albedo)[..., None]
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
    )


def roughness_map(wetness: np.ndarray, dry_roughness: float | np.ndarray, wet_roughness: float) -> np.ndarray:
    """Roughness = lerp(dry, wet, W) (model.md section 6), float32 like the wetness; `dry` a
    number or a map of the wetness's shape."""
    w = np.clip(wetness, 0.0, 1.0).astype(np.float32)
    return (dry_roughness + (wet_roughness - dry_roughness) * w).astype(np.float32)
