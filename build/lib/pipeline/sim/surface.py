"""The structured surface: texture -> height field -> normal map (model.md section 2).

The paper derives the bump map from the texture; so do we: the relative luminance of the
sRGB-decoded texture, scaled to metres, is the height field, and its slopes give the normals
that both steer the droplets and shade the render (the render reads them from `sim/normals.exr`).
numpy only; no Mitsuba here.

Image convention for every map (texture, normals, trail): row 0 is the top edge (v = 1),
column 0 the left edge (u = 0); texel (r, c) is centred at u = (c + 0.5) / W, v = 1 - (r + 0.5) / H.
"""

from __future__ import annotations

from dataclasses import dataclass

import colour
import numpy as np
from scipy.ndimage import gaussian_filter

from ..config import BUILTIN_TEXTURES, SurfaceSection
from ..io.images import read_image
from ..io.simframes import SurfaceMaps

_SRGB = colour.RGB_COLOURSPACES["sRGB"]


def _builtin_texture(section: SurfaceSection) -> np.ndarray:
    """Linear RGB float32 (H, W, 3) of a built-in texture."""
    name = section.texture
    if name in ("brick", "gravel", "grass"):
        import skimage.data

        grey = getattr(skimage.data, name)().astype(np.float64) / 255.0
        return colour.cctf_decoding(np.repeat(grey[..., None], 3, axis=2), function="sRGB").astype(np.float32)

    width_m, height_m = section.size
    longer = max(width_m, height_m)
    cols = max(2, round(section.resolution * width_m / longer))
    rows = max(2, round(section.resolution * height_m / longer))
    if name == "flat":
        # A uniform light plaster: constant luminance, hence exactly zero slope everywhere.
        albedo = colour.cctf_decoding(np.array([0.78, 0.75, 0.70]), function="sRGB")
        return np.broadcast_to(albedo, (rows, cols, 3)).astype(np.float32)
    if name == "sine":
        # Ridges running down the slope: luminance (and so height) varies with u only.
        # Luminance spans 0.2..0.8, so heights are +-0.3 bump_height around the mean.
        u_metres = (np.arange(cols) + 0.5) / cols * width_m
        lum = 0.5 + 0.3 * np.sin(2 * np.pi * u_metres / section.sine_period)
        return np.broadcast_to(lum[None, :, None], (rows, cols, 3)).astype(np.float32)
    raise ValueError(f"unknown built-in texture {name!r}")


def load_texture(section: SurfaceSection) -> np.ndarray:
    """The surface's linear RGB albedo texture, float32 (H, W, 3)."""
    if section.texture in BUILTIN_TEXTURES:
        return _builtin_texture(section)
    return read_image(section.texture)


def relative_luminance(linear_rgb: np.ndarray) -> np.ndarray:
    """Relative luminance Y of linear sRGB/Rec.709 data, float64 (H, W)."""
    return colour.RGB_luminance(linear_rgb.astype(np.float64), _SRGB.primaries, _SRGB.whitepoint)


def height_field(linear_rgb: np.ndarray, bump_height: float, blur: float = 0.0) -> np.ndarray:
    """h(u, v) = bump_height * (Y - mean(Y)) in metres, float64 (H, W), optionally blurred."""
    lum = relative_luminance(linear_rgb)
    if blur > 0:
        lum = gaussian_filter(lum, sigma=blur, mode="nearest")
    return bump_height * (lum - lum.mean())


def tangent_normals(height: np.ndarray, size: tuple[float, float]) -> np.ndarray:
    """Unit tangent-space normals n_ts = normalize(-dh/dx, -dh/dy, 1), float64 (H, W, 3).

    x runs along +u, y along +v (up the slope: towards row 0), derivatives in metres per metre.
    """
    rows, cols = height.shape
    dx = size[0] / cols
    dy = size[1] / rows
    dh_drow, dh_dcol = np.gradient(height, dy, dx)
    # Rows run down the image while y runs up, so dh/dy = -dh/drow.
    n = np.stack([-dh_dcol, dh_drow, np.ones_like(height)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def encode_normals(n_ts: np.ndarray) -> np.ndarray:
    """The normal map Mitsuba's `normalmap` BSDF reads: (n_ts + 1) / 2, float32 (H, W, 3)."""
    return ((n_ts + 1.0) * 0.5).astype(np.float32)


def decode_normals(encoded: np.ndarray) -> np.ndarray:
    """Inverse of encode_normals, as Mitsuba decodes it (2 rgb - 1), float64 (H, W, 3)."""
    return 2.0 * encoded.astype(np.float64) - 1.0


@dataclass(frozen=True)
class Surface:
    """Everything the simulation and the render need to know about the surface."""

    albedo: np.ndarray
    """Linear RGB base colour, float32 (H, W, 3)."""
    height: np.ndarray
    """Height field in metres, float64 (H, W)."""
    normal_map: np.ndarray
    """Encoded tangent-space normal map (n + 1) / 2, float32 (H, W, 3): what the render reads."""
    normals: np.ndarray
    """Decoded normals of `normal_map` (exactly what the render decodes), float64 (H, W, 3)."""

    def maps(self) -> SurfaceMaps:
        """The part the render needs, as the simulation output stores it."""
        return SurfaceMaps(albedo=self.albedo, normal_map=self.normal_map)


def build_surface(section: SurfaceSection) -> Surface:
    albedo = load_texture(section)
    height = height_field(albedo, section.bump_height, section.blur)
    encoded = encode_normals(tangent_normals(height, section.size))
    return Surface(albedo=albedo, height=height, normal_map=encoded, normals=decode_normals(encoded))
