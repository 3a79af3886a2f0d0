"""One simulation frame -> what it changes in the scene (model.md sections 5, 6), numpy only.

Droplet spheres (radius R = a / sin(theta), centre R cos(theta) below the surface) and the
trail-driven surface maps: roughness = lerp(dry, wet, W), base colour darkened where wet.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Shot
from ..geometry import centre_depth, sphere_radius, surface_frame
from ..io.simframes import SurfaceMaps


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
    fy = np.clip((np.arange(rows) + 0.5) / rows * wetness.shape[0] - 0.5, 0, wetness.shape[0] - 1)
    fx = np.clip((np.arange(cols) + 0.5) / cols * wetness.shape[1] - 0.5, 0, wetness.shape[1] - 1)
    r0 = fy.astype(np.int64)
    c0 = fx.astype(np.int64)
    r1 = np.minimum(r0 + 1, wetness.shape[0] - 1)
    c1 = np.minimum(c0 + 1, wetness.shape[1] - 1)
    ty = (fy - r0)[:, None]
    tx = (fx - c0)[None, :]
    top = wetness[r0][:, c0] * (1 - tx) + wetness[r0][:, c1] * tx
    bottom = wetness[r1][:, c0] * (1 - tx) + wetness[r1][:, c1] * tx
    return (top * (1 - ty) + bottom * ty).astype(np.float32)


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
    rough = roughness_map(wetness, shot.trail.dry_roughness, shot.trail.wet_roughness)
    wet_on_albedo = resample_to(np.clip(wetness, 0, 1).astype(np.float32), surface.albedo.shape[:2])
    base = surface.albedo * (1.0 - shot.trail.wet_darkening * wet_on_albedo)[..., None]
    return FrameData(centres=centres, radii=sphere_radius(a, theta), roughness=rough, base_color=base)


def roughness_map(wetness: np.ndarray, dry_roughness: float, wet_roughness: float) -> np.ndarray:
    """Roughness = lerp(dry, wet, W) (model.md section 6), float32 like the wetness."""
    w = np.clip(wetness, 0.0, 1.0).astype(np.float32)
    return (dry_roughness + (wet_roughness - dry_roughness) * w).astype(np.float32)
