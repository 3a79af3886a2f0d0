"""Shot -> Mitsuba scene dict (model.md sections 2, 5, 6): the surface, the integrator, and what
the modules beside it build (camera, lights, pane and backplate, the drop geometry's pool).

`scene_dict` is a pure function of the shot, the surface maps and one frame's droplets and
wetness (`frame.FrameData`): a nested dict for `mi.load_dict`, testable without rendering.
`update.FrameUpdater` then changes that one loaded scene frame by frame.

Geometry: the surface is Mitsuba's `rectangle` ([-1, 1]^2 in local xy, uv = (x + 1) / 2,
(y + 1) / 2, shading frame s = dp_du, t = dp_dv). Its transform sends local x to world +u and
local y to world +v, so Mitsuba's uv and tangent frame are the simulation's. Mitsuba's bitmap
maps v = 0 to the first row of its data while our maps keep v = 1 in row 0, so every map is
flipped vertically on its way in (`plugins.to_mitsuba_rows`). The drops are the pool of the
shot's `render.droplet_geometry` (`geometries`: caps, spheres or mesh).
"""

from __future__ import annotations

from typing import Any

import mitsuba as mi
import numpy as np

from ..config import Shot
from ..io.simframes import SurfaceMaps
from ..surfaces import surface_kind
from .camera import sensor_dict
from .channels import aov_list
from .falling import falling_shapes
from .frame import FrameData, WetMaterial, wet_material
from .geometries import geometry_for
from .lights import lights_dict
from .pane import BACKGROUND_ID, background_dict, pane_bsdf
from .plugins import AIR_IOR, bitmap, scalar_transform, triangle_mesh, vec
from .wetmix import register as register_wetmix
from .wipers import wiper_shapes

SURFACE_ID = "surface"

# Mitsuba's principled BSDF picks its main specular lobe for a BSDF sample as often as its diffuse
# one. On a surface rough everywhere (roughness >= 0.5, GGX alpha >= 0.25) that lobe is broad and
# weak: the diffuse samples and the window's light samples already find what it reflects, and many
# of its own samples leave below the surface, so half the bounces are spent for little. Sampled a
# twentieth as often (unbiased at any rate: a sample is weighed by the lobes' mixture pdf, and the
# diffuse lobe reaches every direction above the surface), the default shot's 16 spp frame at
# 640x360 went from 0.0032 to 0.0026 RMSE for about 1.08x its time. Below roughness 0.5 the lobe
# starts to hold the window's highlight (at 0.3, sampling it less raised the noise from 0.016 to
# 0.022), so there the rate stays Mitsuba's (docs/rendering.md).
BROAD_SPECULAR_ROUGHNESS = 0.5
BROAD_SPECULAR_SAMPLING_RATE = 0.05


def main_specular_sampling_rate(material: WetMaterial) -> float:
    """The principled BSDF's `main_specular_sampling_rate` (relative to its diffuse lobe's 1): a
    twentieth where the material is rough everywhere, dry and wet (its roughness map's smoothest
    texel counts), else Mitsuba's 1."""
    smoothest = min(float(np.min(material.dry_roughness)), float(material.wet_roughness))
    return BROAD_SPECULAR_SAMPLING_RATE if smoothest >= BROAD_SPECULAR_ROUGHNESS else 1.0


def surface_matrix(shot: Shot) -> np.ndarray:
    """4x4 to_world of a plane's rectangle: local x -> +u (W/2), local y -> +v (H/2), local z -> N'."""
    x_axis, v_axis, normal = (vec(a) for a in surface_kind(shot.surface).facing_frame())
    w, h = shot.surface.size
    m = np.eye(4)
    m[:3, 0] = x_axis * (w / 2)
    m[:3, 1] = v_axis * (h / 2)
    m[:3, 2] = normal
    return m


def surface_shape(shot: Shot, bsdf: dict[str, Any]) -> Any:
    """The surface's Mitsuba shape with its BSDF: a plane's rectangle (a dict), or a mesh of the
    triangles its kind gives (smooth normals and the chart's uv, so the normal map and every map lie
    on it as on the plane; Mitsuba's shading frame follows dp/du, +u)."""
    triangles = surface_kind(shot.surface).triangles()
    if triangles is None:
        return {"type": "rectangle", "to_world": scalar_transform(surface_matrix(shot)), "bsdf": bsdf}
    positions, normals, uv, faces = triangles
    mesh = triangle_mesh(SURFACE_ID, positions, faces, normals, uv)
    mesh.set_bsdf(mi.load_dict(bsdf))
    return mesh


def integrator_dict(shot: Shot, aovs: bool) -> dict[str, Any]:
    """`droplet_path` (transparent shadows; `path` when render.transparent_shadows is false or in
    a scalar variant) with the shot's depth; wrapped in `aov` for depth, shading normal and
    albedo when aovs are asked for."""
    kind = "path"
    # A Python integrator in a scalar variant runs Python per sample (hours per frame): the scalar
    # fallback keeps Mitsuba's own `path` and so the black-shadow limitation under a sun.
    if shot.render.transparent_shadows and not mi.variant().startswith("scalar"):
        from .integrators import SPLIT_DEPTH_THROUGH_GLASS, register

        kind = register()
    inner: dict[str, Any] = {"type": kind, "max_depth": shot.render.max_depth}
    if kind != "path":  # shadow rays weigh droplet interfaces by the droplets' own Fresnel
        inner["eta"] = shot.droplets.ior / AIR_IOR
        if shot.render.clamp is not None:
            inner["clamp"] = shot.render.clamp
        if shot.render.splits:
            inner["split"] = True
            if shot.surface.material == "pane":  # light inside the drops meets the glass: split there too
                inner["split_depth"] = SPLIT_DEPTH_THROUGH_GLASS
    if not aovs:
        return inner
    return {"type": "aov", "aovs": aov_list(), "image": inner}


def opaque_bsdf(shot: Shot, surface: SurfaceMaps, first: FrameData) -> dict[str, Any]:
    """The opaque surface: a principled BSDF under the normal map, each wet parameter (model.md 6)
    a `wetmix` of its dry and fully wet value by the frame's wetness W, one bitmap they all share
    (the only map a frame updates, `update.FrameUpdater`)."""
    mix = register_wetmix()
    material = wet_material(shot, surface)
    wetness = mi.load_dict(bitmap(first.wetness, raw=True))

    def wet(dry: Any, wet: Any) -> dict[str, Any]:
        return {"type": mix, "dry": dry, "wet": wet, "wetness": wetness}

    dry_rough = material.dry_roughness
    principled: dict[str, Any] = {
        "type": "principled",
        "base_color": wet(bitmap(material.dry_color, raw=False), bitmap(material.wet_color, raw=False)),
        "roughness": wet(dry_rough if np.isscalar(dry_rough) else bitmap(dry_rough, raw=True), material.wet_roughness),
        "main_specular_sampling_rate": main_specular_sampling_rate(material),
    }
    if material.wet_coat > 0:
        # The trail's water film: a clear coat of strength wet_coat * W over the dry material;
        # gloss 0.9 = coat alpha ~0.011 (lerp(0.1, 0.001, gloss)).
        principled["clearcoat"] = wet(0.0, material.wet_coat)
        principled["clearcoat_gloss"] = 0.9
    if material.tinted:  # porous ground (frame.porous_wet_albedo): the wet base lobe reflects coloured
        principled["spec_tint"] = wet(0.0, 1.0)
    return {"type": "normalmap", "normalmap": bitmap(surface.normal_map, raw=True), "bsdf": principled}


def surface_bsdf(shot: Shot, surface: SurfaceMaps, first: FrameData) -> dict[str, Any]:
    return pane_bsdf(shot, surface, first) if shot.surface.material == "pane" else opaque_bsdf(shot, surface, first)


def load_scene(desc: dict[str, Any]) -> Any:
    """The Mitsuba scene of a `scene_dict`, its objects built one after the other on this thread.
    Mitsuba's default loads a dictionary's objects on a pool of threads; this scene's plugins
    written in Python (droplet_path, wetmix, wetglass) would then be constructed off the thread
    that holds the interpreter, and one full test run saw the parser fail on a corrupted string
    while loading (`droplets refs`, an area light). Serial loading costs nothing measurable here
    (window_rain: 0.05 s either way)."""
    return mi.load_dict(desc, parallel=False)


def scene_dict(
    shot: Shot, surface: SurfaceMaps, first: FrameData, pool_size: int, aovs: bool | None = None,
    geometry_plan: dict[str, Any] | None = None, falling: int = 0,
) -> dict:
    """The whole scene for `mi.load_dict`, with a pool of `pool_size` drops of the shot's
    geometry (`geometries`): `first`'s drops placed, the rest parked. `geometry_plan`: the render
    plan's choices for the geometry (None: planned from `first` alone). `falling`: the falling
    drops' pool (the render plan's capacity; 0: none, the scene as without them). Needs a Mitsuba variant
    set (transforms, tensors, the mesh)."""
    if pool_size < len(first.radii):
        raise ValueError(f"pool of {pool_size} drops is smaller than the frame's {len(first.radii)} droplets")
    aovs = shot.render.aovs if aovs is None else aovs
    scene: dict[str, Any] = {
        "type": "scene",
        "integrator": integrator_dict(shot, aovs),
        "sensor": sensor_dict(shot),
        SURFACE_ID: surface_shape(shot, surface_bsdf(shot, surface, first)),
        "water": {"type": "dielectric", "int_ior": shot.droplets.ior, "ext_ior": AIR_IOR},
    }
    scene.update(lights_dict(shot))
    if shot.surface.material == "pane" and shot.background.image:
        scene[BACKGROUND_ID] = background_dict(shot)
    scene.update(geometry_for(shot).shapes(shot, first, pool_size, geometry_plan, scene["water"]))
    scene.update(wiper_shapes(shot, first.blades, first.pivots))
    scene.update(falling_shapes(shot, first.falling, falling))
    return scene
