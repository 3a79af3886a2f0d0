"""The structured surface: texture -> height field -> normal map (model.md section 2).

For a photo (a texture path, the built-ins brick/gravel/grass, base_color alone) the paper's rule
holds: the relative luminance of the sRGB-decoded texture, scaled to metres, is the height field
(`invert_height` flips it). The procedural built-ins (textures.py) bring their own height field;
a PBR set brings a height map or a normal map, and optionally a dry roughness map. The normals
steer the droplets and shade the render (the render reads them from `sim/normals.exr`): one set
of maps for both. numpy only; no Mitsuba here.

Image convention for every map (texture, normals, trail): row 0 is the top edge (v = 1),
column 0 the left edge (u = 0); texel (r, c) is centred at u = (c + 0.5) / W, v = 1 - (r + 0.5) / H.
"""

from __future__ import annotations

from dataclasses import dataclass

import colour
import numpy as np
from scipy.ndimage import gaussian_filter

from ..config import BUILTIN_TEXTURES, PROCEDURAL_TEXTURES, SurfaceSection
from ..errors import InputError
from ..io.images import read_image
from ..io.simframes import SurfaceMaps
from ..texels import longer_side_shape
from .textures import PROCEDURAL, Texture

_SRGB = colour.RGB_COLOURSPACES["sRGB"]


def _builtin_texture(section: SurfaceSection) -> np.ndarray:
    """Linear RGB float32 (H, W, 3) of a built-in texture."""
    name = section.texture
    if name in ("brick", "gravel", "grass"):
        import skimage.data

        grey = getattr(skimage.data, name)().astype(np.float64) / 255.0
        return colour.cctf_decoding(np.repeat(grey[..., None], 3, axis=2), function="sRGB").astype(np.float32)

    rows, cols = texel_shape(section)
    if name == "flat":
        # A uniform light plaster: constant luminance, hence exactly zero slope everywhere.
        albedo = colour.cctf_decoding(np.array([0.78, 0.75, 0.70]), function="sRGB")
        return np.broadcast_to(albedo, (rows, cols, 3)).astype(np.float32)
    if name == "sine":
        # Ridges running down the slope: luminance (and so height) varies with u only.
        # Luminance spans 0.2..0.8, so heights are +-0.3 bump_height around the mean.
        u_metres = (np.arange(cols) + 0.5) / cols * section.size[0]
        lum = 0.5 + 0.3 * np.sin(2 * np.pi * u_metres / section.sine_period)
        return np.broadcast_to(lum[None, :, None], (rows, cols, 3)).astype(np.float32)
    raise ValueError(f"unknown built-in texture {name!r}")


def texel_shape(section: SurfaceSection) -> tuple[int, int]:
    """(rows, cols) of a generated texture: `resolution` texels on the longer side of the surface."""
    return longer_side_shape(section.size, section.resolution, minimum=2)


def procedural_texture(section: SurfaceSection, seed: int = 0) -> Texture:
    """Albedo and height (metres) of a procedural built-in, tileable, the same for the same seed."""
    rows, cols = texel_shape(section)
    return PROCEDURAL[section.texture](rows, cols, section.size, seed, section.bump_height)


def load_texture(section: SurfaceSection, seed: int = 0) -> np.ndarray:
    """The surface's linear RGB albedo texture, float32 (H, W, 3)."""
    if section.base_color:
        return read_image(section.base_color)
    if section.texture in PROCEDURAL_TEXTURES:
        return procedural_texture(section, seed).albedo
    if section.texture in BUILTIN_TEXTURES:
        return _builtin_texture(section)
    return read_image(section.texture)


def read_data_image(path: str) -> np.ndarray:
    """A non-colour image (height, normal, roughness) as stored, float64 (H, W, 3) in [0, 1] for
    8/16-bit files: read_image decodes sRGB, so encode it back; EXR values are taken as they are."""
    pixels = read_image(path).astype(np.float64)
    if str(path).lower().endswith(".exr"):
        return pixels
    return np.asarray(colour.cctf_encoding(np.clip(pixels, 0.0, 1.0), function="sRGB"), dtype=np.float64)


def _fit(image: np.ndarray, shape: tuple[int, int], key: str) -> np.ndarray:
    if image.shape[:2] != shape:
        raise InputError(f"surface.{key}: is {image.shape[1]}x{image.shape[0]} pixels, base_color "
                         f"{shape[1]}x{shape[0]}: the maps of a texture set must have one size")
    return image


def map_normals(encoded_rgb: np.ndarray, convention: str) -> np.ndarray:
    """Unit tangent-space normals (+x = +u, +y = +v) from a normal-map image's RGB in [0, 1].

    OpenGL maps store +y up the image (our +v); DirectX maps store it down, so green is flipped."""
    n = 2.0 * encoded_rgb[..., :3].astype(np.float64) - 1.0
    if convention == "directx":
        n[..., 1] = -n[..., 1]
    n[..., 2] = np.maximum(n[..., 2], 1e-3)  # a normal map never points into the surface
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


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


def integrate_normals(n_ts: np.ndarray, size: tuple[float, float]) -> np.ndarray:
    """The height field (metres, mean zero) whose slopes best fit the normals (Frankot-Chellappa,
    least squares in Fourier space; the map is taken as periodic)."""
    rows, cols = n_ts.shape[:2]
    dx, dy = size[0] / cols, size[1] / rows
    nz = np.maximum(n_ts[..., 2], 1e-3)
    dh_dx = -n_ts[..., 0] / nz
    dh_drow = n_ts[..., 1] / nz  # y runs up, rows run down
    kx = 2 * np.pi * np.fft.fftfreq(cols, dx)[None, :]
    ky = 2 * np.pi * np.fft.fftfreq(rows, dy)[:, None]
    denom = kx**2 + ky**2
    denom[0, 0] = 1.0
    spectrum = (-1j * kx * np.fft.fft2(dh_dx) - 1j * ky * np.fft.fft2(dh_drow)) / denom
    spectrum[0, 0] = 0.0
    return np.real(np.fft.ifft2(spectrum))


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
    roughness: np.ndarray | None = None
    """Dry roughness (alpha) map from surface.roughness_map, float32 (H, W); None: trail.dry_roughness."""

    def maps(self) -> SurfaceMaps:
        """The part the render needs, as the simulation output stores it."""
        return SurfaceMaps(albedo=self.albedo, normal_map=self.normal_map, roughness=self.roughness)


def build_surface(section: SurfaceSection, seed: int = 0) -> Surface:
    """Albedo, height, normal map and optional dry roughness of the surface; `seed` (the shot's
    seed) drives the procedural built-ins."""
    if not section.base_color and section.texture in PROCEDURAL_TEXTURES:
        tex = procedural_texture(section, seed)
        albedo = tex.albedo
        height = gaussian_filter(tex.height, sigma=section.blur, mode="wrap") if section.blur > 0 else tex.height
    else:
        albedo = load_texture(section, seed)
        shape = albedo.shape[:2]
        if section.height_map:
            grey = relative_luminance(_fit(read_data_image(section.height_map), shape, "height_map"))
            if section.blur > 0:
                grey = gaussian_filter(grey, sigma=section.blur, mode="nearest")
            height = section.bump_height * (grey - grey.mean())
        else:
            height = height_field(albedo, section.bump_height, section.blur)
            if section.invert_height:
                height = -height
    if section.normal_map:
        image = _fit(read_data_image(section.normal_map), albedo.shape[:2], "normal_map")
        n_ts = map_normals(image, section.normal_convention)
        height = integrate_normals(n_ts, section.size)
    else:
        n_ts = tangent_normals(height, section.size)
    encoded = encode_normals(n_ts)
    roughness = None
    if section.roughness_map:
        grey = relative_luminance(_fit(read_data_image(section.roughness_map), albedo.shape[:2], "roughness_map"))
        roughness = np.clip(grey, 0.0, 1.0).astype(np.float32)
    return Surface(albedo=albedo, height=height, normal_map=encoded, normals=decode_normals(encoded),
                   roughness=roughness)
