"""Shot -> Mitsuba scene: the only module that knows Mitsuba plugin names (model.md sections 2, 5, 6).

`scene_dict` is a pure function of the shot, the surface maps and one frame's droplets and
wetness (`frame.FrameData`): a nested dict for `mi.load_dict`, testable without rendering.
`update.FrameUpdater` then changes that one loaded scene frame by frame.

Geometry: the surface is Mitsuba's `rectangle` ([-1, 1]^2 in local xy, uv = (x + 1) / 2,
(y + 1) / 2, shading frame s = dp_du, t = dp_dv). Its transform sends local x to world +u and
local y to world +v, so Mitsuba's uv and tangent frame are the simulation's. Mitsuba's bitmap
maps v = 0 to the first row of its data while our maps keep v = 1 in row 0, so every map is
flipped vertically on its way in (`to_mitsuba_rows`).

A droplet is a `dielectric` sphere of radius R = a / sin(theta) centred R cos(theta) below the
surface (model.md section 5); the pool holds a fixed number of spheres and parks the unused
ones, shrunk, behind the surface, so droplets can come and go without changing the scene's shape.
Pools above MESH_ABOVE droplets are one merged, flat-shaded triangle mesh instead (measured
faster there, see `droplets bench render`), updated through its vertex positions. `caps` (the
default, `auto`) is one merged mesh of the drops' caps only, each shaped by the simulation's
state (elongation, heading; round without them), updated through its vertex positions and normals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mitsuba as mi
import numpy as np

from ..config import Shot
from ..geometry import surface_frame
from ..io.images import read_image
from ..io.simframes import SurfaceMaps
from .frame import FrameData, wet_pane_ior

AIR_IOR = 1.000277
DROP_PREFIX = "drop"
SURFACE_ID = "surface"
# Parked (unused) pool spheres: this radius (metres) this far behind the surface centre. The
# opaque surface hides them from the camera and they are too small to shadow anything.
PARK_RADIUS = 1e-5
PARK_DEPTH = 0.01
# The default window keeps at least this distance (metres) from what the camera looks at.
WINDOW_MIN_DISTANCE = 1.0
# Default-camera margin around the surface, as a fraction of its size.
FRAME_MARGIN = 1.06


def drop_key(index: int) -> str:
    return f"{DROP_PREFIX}{index:05d}"


def to_mitsuba_rows(image: np.ndarray) -> np.ndarray:
    """Our maps keep v = 1 in row 0; Mitsuba's bitmap reads row 0 at v = 0: flip the rows."""
    data = image if image.ndim == 3 else image[..., None]
    return np.ascontiguousarray(data[::-1], dtype=np.float32)


def _vec(a: Any) -> np.ndarray:
    return np.asarray(a, dtype=np.float64)


# --- transforms ----------------------------------------------------------------------------------


def surface_matrix(shot: Shot) -> np.ndarray:
    """4x4 to_world of the rectangle: local x -> +u (W/2), local y -> +v (H/2), local z -> N'."""
    x_axis, v_axis, normal = (_vec(a) for a in surface_frame(shot.surface.tilt))
    w, h = shot.surface.size
    m = np.eye(4)
    m[:3, 0] = x_axis * (w / 2)
    m[:3, 1] = v_axis * (h / 2)
    m[:3, 2] = normal
    return m


def sphere_matrix(centre: np.ndarray, radius: float) -> np.ndarray:
    m = np.diag([radius, radius, radius, 1.0])
    m[:3, 3] = centre
    return m


def park_centre(shot: Shot) -> np.ndarray:
    return -PARK_DEPTH * _vec(surface_frame(shot.surface.tilt)[2])


def look_at_matrix(origin: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Mitsuba's look_at as a matrix (local +z towards the target), numpy so tests need no variant."""
    direction = target - origin
    direction /= np.linalg.norm(direction)
    left = np.cross(up, direction)
    if np.linalg.norm(left) < 1e-9:
        raise ValueError("camera up vector is parallel to the viewing direction")
    left /= np.linalg.norm(left)
    new_up = np.cross(direction, left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left, new_up, direction, origin
    return m


@dataclass(frozen=True)
class CameraPlacement:
    origin: np.ndarray
    target: np.ndarray
    up: np.ndarray


def camera_placement(shot: Shot) -> CameraPlacement:
    """The shot's camera, or by default one on the surface normal that frames the surface
    (`framing`: all of it, or cropped to fill the frame)."""
    cam = shot.camera
    _, v_axis, normal = (_vec(a) for a in surface_frame(shot.surface.tilt))
    target = _vec(cam.target) if cam.target is not None else np.zeros(3)
    # Image up defaults to up the slope, which is world +z on a wall and still defined on a floor.
    up = _vec(cam.up) if cam.up is not None else v_axis
    if cam.position is not None:
        return CameraPlacement(_vec(cam.position), target, up)
    width_px, height_px = shot.render.resolution
    tan_x = math.tan(math.radians(cam.fov) / 2)
    tan_y = tan_x * height_px / width_px
    w, h = shot.surface.size
    if cam.framing == "fill":  # the tighter side fills the frame, a little inside the edges
        distance = min(w / 2 / tan_x, h / 2 / tan_y) / FRAME_MARGIN
    else:
        distance = FRAME_MARGIN * max(w / 2 / tan_x, h / 2 / tan_y)
    return CameraPlacement(target + distance * normal, target, up)


def window_centre(shot: Shot, camera: CameraPlacement) -> np.ndarray:
    """Default window: a softbox behind the photographer, a little above and to the left, so its
    mirror image falls on the surface (the glossy wet trails and droplets catch it) while the
    camera's frustum never shows it."""
    if shot.light.window_position is not None:
        return _vec(shot.light.window_position)
    view = camera.target - camera.origin
    distance = np.linalg.norm(view)
    view /= distance
    side = np.cross(view, camera.up)
    side /= np.linalg.norm(side)
    up = np.cross(side, view)
    point = camera.origin + distance * (-0.15 * side + 0.25 * up - 0.3 * view)
    # A close-up camera must not pull the window onto the wall (it would flood the frame):
    # keep it at least WINDOW_MIN_DISTANCE from the target, in the same direction.
    offset = point - camera.target
    reach = np.linalg.norm(offset)
    return camera.target + offset / reach * max(reach, WINDOW_MIN_DISTANCE)


# --- the scene dictionary -----------------------------------------------------------------------


def scalar_transform(m: np.ndarray) -> mi.ScalarTransform4f:
    return mi.ScalarTransform4f(m.tolist())


def _bitmap(data: np.ndarray, raw: bool) -> dict[str, Any]:
    return {
        "type": "bitmap",
        "data": mi.TensorXf(to_mitsuba_rows(data)),
        "raw": raw,
        "filter_type": "bilinear",
        # Clamp like the simulation's sampler: edge texels extend, nothing wraps.
        "wrap_mode": "clamp",
    }


def _sensor(shot: Shot) -> dict[str, Any]:
    cam = shot.camera
    place = camera_placement(shot)
    width, height = shot.render.resolution
    sensor: dict[str, Any] = {
        "type": "perspective",
        "fov": cam.fov,
        "fov_axis": "x",
        "to_world": scalar_transform(look_at_matrix(place.origin, place.target, place.up)),
        "near_clip": 1e-3,
        "far_clip": 1e3,
        "film": {
            "type": "hdrfilm",
            "width": width,
            "height": height,
            "pixel_format": "rgba",
            # Box, not gaussian: each pixel averages only its own samples, which drjit adds in
            # one thread in a fixed order, so frames are byte-identical run to run (a gaussian
            # spreads samples into neighbours that other threads add to; see loop.LLVM_BLOCK_LANES).
            "rfilter": {"type": "box"},
        },
        "sampler": {"type": "independent", "sample_count": shot.render.spp},
    }
    if cam.aperture is not None:
        sensor.update(type="thinlens", aperture_radius=cam.aperture, focus_distance=cam.focus_distance)
    return sensor


def _area_light(centre: np.ndarray, target: np.ndarray, size: tuple[float, float], radiance: float) -> dict:
    up = np.array([0.0, 0.0, 1.0])
    if abs(np.dot(up, (target - centre) / np.linalg.norm(target - centre))) > 0.99:
        up = np.array([0.0, 1.0, 0.0])
    m = look_at_matrix(centre, target, up) @ np.diag([size[0] / 2, size[1] / 2, 1.0, 1.0])
    return {
        "type": "rectangle",
        "to_world": scalar_transform(m),
        "emitter": {"type": "area", "radiance": {"type": "rgb", "value": radiance}},
        # The back of the window is black: it should neither reflect nor hide the scene's light.
        "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}},
    }


# The window's radiance at `radiance = 1`: it subtends about 0.3 sr from the surface, so this
# gives a mid-grey wall an exposure comparable to the other light types.
STUDIO_WINDOW_RADIANCE = 5.0
# Measured here: a sunlit white diffuse wall reads about 0.2, the blue sky 0.1-0.25 in Mitsuba's
# sunsky units; twice that exposes a sunlit surface like the studio light at `radiance = 1`.
SUNSKY_EXPOSURE = 2.0
# Envmaps are authored Y up (lat-long, Mitsuba's convention); our world is Z up.
ENVMAP_Y_UP_TO_Z_UP = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=float)


def _sky_rotation(facing_deg: float, tilt_deg: float) -> np.ndarray:
    """Rotation about world z taking the sky's compass to ours, so the surface faces `facing`.

    Measured on Mitsuba 3.9's sunsky: the noon sun lies along its local +x (south) and the
    afternoon sun along +y (west). Compass azimuth A (0 north, 90 east) is then the local
    horizontal direction (-cos A, -sin A); the surface's outward normal points along world -y.
    """
    a = math.radians(facing_deg)
    local = math.atan2(-math.sin(a), -math.cos(a))
    phi = -math.pi / 2 - local
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)


def _lights(shot: Shot) -> dict[str, Any]:
    light = shot.light
    out: dict[str, Any] = {}
    camera = camera_placement(shot)
    if light.type == "studio":
        window = STUDIO_WINDOW_RADIANCE * light.radiance
        out["window"] = _area_light(window_centre(shot, camera), camera.target, light.window_size, window)
        if light.environment > 0:
            out["sky"] = {"type": "constant", "radiance": {"type": "rgb", "value": light.environment}}
    elif light.type == "constant":
        out["sky"] = {"type": "constant", "radiance": {"type": "rgb", "value": light.radiance}}
    elif light.type == "envmap":
        out["sky"] = {
            "type": "envmap",
            # Decoded by our own reader, so every format `check` accepts renders (Mitsuba's
            # loader reads no TIFF, for one), with the same sRGB decoding as the texture.
            "bitmap": mi.Bitmap(read_image(light.envmap)),
            "scale": light.radiance,
            "to_world": scalar_transform(ENVMAP_Y_UP_TO_Z_UP),
        }
    elif light.type == "sunsky":
        sky: dict[str, Any] = {
            "type": "sunsky",
            "turbidity": light.turbidity,
            "sun_scale": light.radiance * light.sun_scale * SUNSKY_EXPOSURE,
            "sky_scale": light.radiance * SUNSKY_EXPOSURE,
        }
        if light.sun_direction is not None:
            sky["sun_direction"] = mi.ScalarVector3f(light.sun_direction)
        else:
            year, month, day = light.date
            minutes = (light.hour % 1.0) * 60
            sky["to_world"] = scalar_transform(_sky_rotation(light.facing, shot.surface.tilt))
            sky.update(
                latitude=light.latitude,
                longitude=light.longitude,
                timezone=light.timezone,
                year=year,
                month=month,
                day=day,
                hour=int(light.hour),
                minute=int(minutes),
                second=(minutes % 1.0) * 60,
            )
        out["sky"] = sky
        if light.fill > 0:
            # A soft window fill (as a reflector would give on set) so droplet shadows are not black.
            fill = STUDIO_WINDOW_RADIANCE * light.fill
            out["window"] = _area_light(window_centre(shot, camera), camera.target, light.window_size, fill)
    else:  # pragma: no cover - the config's Literal makes this unreachable
        raise ValueError(f"unknown light type {light.type!r}")
    return out


# --- the pane and what is seen through it ------------------------------------------------------

BACKGROUND_ID = "background"
# The default backplate overfills the view through the pane by this factor (thin-lens blur and
# parallax at the edges must not show its border).
BACKGROUND_MARGIN = 1.25


def _pane_bsdf(shot: Shot, surface: SurfaceMaps, first: FrameData | None = None) -> dict[str, Any]:
    """A thin glass sheet: Mitsuba's `thindielectric` (both faces, straight-through transmission,
    the multiply reflected Fresnel of a slab), under `normalmap` when the surface has relief, so
    patterned glass shows its pattern in the reflections. Where the trail map is wet (trail.pane_film)
    it blends to wet glass: the reflectance of air|water|glass (frame.wet_pane_ior) under the film's
    own surface normals, so a runner's track shows in the reflections."""
    glass: dict[str, Any] = {"type": "thindielectric", "int_ior": shot.surface.pane_ior, "ext_ior": AIR_IOR}
    encoded = np.asarray(surface.normal_map)
    if not np.allclose(encoded[..., :2], 0.5, atol=1e-4):  # relief: patterned glass
        glass = {"type": "normalmap", "normalmap": _bitmap(encoded, raw=True), "bsdf": glass}
    if first is None or first.film is None:
        return glass
    wet = {"type": "thindielectric", "int_ior": wet_pane_ior(shot.surface.pane_ior), "ext_ior": AIR_IOR}
    return {
        "type": "blendbsdf",
        "weight": _bitmap(first.film, raw=True),
        "bsdf_0": glass,
        "bsdf_1": {"type": "normalmap", "normalmap": _bitmap(first.film_normals, raw=True), "bsdf": wet},
    }


def background_matrix(shot: Shot, aspect: float) -> np.ndarray:
    """4x4 to_world of the backplate rectangle: `distance` behind the pane (away from the camera),
    facing it (local z = the surface normal), centred where the view axis meets its plane, local
    x along +u and y along +v (image up = up the slope); `aspect` = image height / width."""
    x_axis, v_axis, normal = (_vec(a) for a in surface_frame(shot.surface.tilt))
    bg = shot.background
    place = camera_placement(shot)
    plane = -bg.distance * normal
    view = place.target - place.origin
    view /= np.linalg.norm(view)
    toward = float(view @ normal)
    depth = float((place.origin - plane) @ normal)  # camera's distance from the backplate's plane
    if toward < -1e-3:  # the camera looks through the pane: centre on its view axis
        reach = float((plane - place.origin) @ normal) / toward
        centre = place.origin + reach * view
    else:
        reach = max(depth, bg.distance)
        centre = plane
    width = bg.width
    if width is None:
        width_px, height_px = shot.render.resolution
        tan_x = math.tan(math.radians(shot.camera.fov) / 2)
        tan_y = tan_x * height_px / width_px
        cam = shot.camera  # a thin lens spreads each point of the pane over a disc on the plate
        blur = 0.0 if cam.aperture is None else 2 * cam.aperture * max(reach / cam.focus_distance - 1, 0.0)
        width = BACKGROUND_MARGIN * max(2 * reach * tan_x, 2 * reach * tan_y / aspect) + blur
    m = np.eye(4)
    m[:3, 0] = x_axis * (width / 2)
    m[:3, 1] = v_axis * (width * aspect / 2)
    m[:3, 2] = normal
    m[:3, 3] = centre
    return m


def _background(shot: Shot) -> dict[str, Any]:
    """The backplate: a rectangle emitting the image (scaled by `radiance`) towards the pane; its
    own surface is black, so it neither reflects the lights nor adds anything but the image."""
    pixels = np.asarray(read_image(shot.background.image), dtype=np.float32)
    if pixels.ndim == 2:
        pixels = np.repeat(pixels[..., None], 3, axis=-1)
    pixels = pixels[..., :3] * np.float32(shot.background.radiance)
    aspect = pixels.shape[0] / pixels.shape[1]
    return {
        "type": "rectangle",
        "to_world": scalar_transform(background_matrix(shot, aspect)),
        "emitter": {"type": "area", "radiance": _bitmap(pixels, raw=False)},
        "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}},
    }


def integrator_dict(shot: Shot, aovs: bool) -> dict[str, Any]:
    """`droplet_path` (transparent shadows; `path` when render.transparent_shadows is false or in
    a scalar variant) with the shot's depth; wrapped in `aov` for depth, shading normal and
    albedo when aovs are asked for."""
    kind = "path"
    # A Python integrator in a scalar variant runs Python per sample (hours per frame): the scalar
    # fallback keeps Mitsuba's own `path` and so the black-shadow limitation under a sun.
    if shot.render.transparent_shadows and not mi.variant().startswith("scalar"):
        from .integrators import register

        kind = register()
    inner: dict[str, Any] = {"type": kind, "max_depth": shot.render.max_depth}
    if kind != "path":  # shadow rays weigh droplet interfaces by the droplets' own Fresnel
        inner["eta"] = shot.droplets.ior / AIR_IOR
    if not aovs:
        return inner
    return {"type": "aov", "aovs": "z:depth,n:sh_normal,alb:albedo", "image": inner}


AOV_CHANNELS = ("Z", "N.X", "N.Y", "N.Z", "albedo.R", "albedo.G", "albedo.B")


def scene_dict(
    shot: Shot, surface: SurfaceMaps, first: FrameData, pool_size: int, aovs: bool | None = None
) -> dict:
    """The whole scene for `mi.load_dict`, with a pool of `pool_size` droplets (spheres or one
    merged mesh, `droplet_geometry`): the first frame's droplets placed, the rest parked.
    Needs a Mitsuba variant set (transforms, tensors, the mesh)."""
    if pool_size < len(first.radii):
        raise ValueError(
            f"pool of {pool_size} spheres is smaller than the frame's {len(first.radii)} droplets"
        )
    aovs = shot.render.aovs if aovs is None else aovs
    scene: dict[str, Any] = {
        "type": "scene",
        "integrator": integrator_dict(shot, aovs),
        "sensor": _sensor(shot),
        SURFACE_ID: {
            "type": "rectangle",
            "to_world": scalar_transform(surface_matrix(shot)),
            "bsdf": _pane_bsdf(shot, surface, first) if shot.surface.material == "pane" else {
                "type": "normalmap",
                "normalmap": _bitmap(surface.normal_map, raw=True),
                "bsdf": {
                    "type": "principled",
                    "base_color": _bitmap(first.base_color, raw=False),
                    "roughness": _bitmap(first.roughness, raw=True),
                    # The trail's water film (model.md 6): a clear coat of strength wet_coat * W
                    # over the dry material; gloss 0.9 = coat alpha ~0.011 (lerp(0.1, 0.001, gloss)).
                    **(
                        {"clearcoat": _bitmap(first.coat, raw=True), "clearcoat_gloss": 0.9}
                        if shot.trail.wet_coat > 0 and first.coat is not None
                        else {}
                    ),
                    # Porous ground (frame.porous_wet_albedo): the wet base lobe reflects coloured.
                    **({"spec_tint": _bitmap(first.spec_tint, raw=True)} if first.spec_tint is not None else {}),
                },
            },
        },
        "water": {"type": "dielectric", "int_ior": shot.droplets.ior, "ext_ior": AIR_IOR},
    }
    scene.update(_lights(shot))
    if shot.surface.material == "pane" and shot.background.image:
        scene[BACKGROUND_ID] = _background(shot)
    if droplet_geometry(shot, pool_size) == "caps":
        if pool_size == 0:  # an empty mesh cannot be traced
            return scene
        tess = scene_cap_tessellation(shot, first)
        mesh = caps_mesh(shot, pool_size, tess)
        mesh.set_bsdf(mi.load_dict(scene["water"]))
        mi_params = mi.traverse(mesh)
        positions, normals = caps_positions(shot, first, pool_size, tess)
        set_buffer(mi_params, "vertex_positions", positions)
        if len(normals):
            set_buffer(mi_params, "vertex_normals", normals)
        mi_params.update()
        scene[DROPS_MESH_ID] = mesh
        return scene
    if droplet_geometry(shot, pool_size) == "mesh":
        if pool_size == 0:  # an empty mesh cannot be traced
            return scene
        mesh = droplet_mesh(pool_size)
        mesh.set_bsdf(mi.load_dict(scene["water"]))
        mi_params = mi.traverse(mesh)
        mi_params["vertex_positions"] = mi.Float(mesh_positions(first, pool_size, park_centre(shot)))
        mi_params.update()
        scene[DROPS_MESH_ID] = mesh
        return scene
    parked = park_centre(shot)
    for i in range(pool_size):
        placed = i < len(first.radii)
        m = sphere_matrix(first.centres[i], first.radii[i]) if placed else sphere_matrix(parked, PARK_RADIUS)
        scene[drop_key(i)] = {
            "type": "sphere",
            "to_world": scalar_transform(m),
            "bsdf": {"type": "ref", "id": "water"},
        }
    return scene


# --- the merged-mesh droplet pool (many droplets) ---------------------------------------------

DROPS_MESH_ID = "drops"
# Above this many droplets in the pool one merged mesh renders faster than analytic spheres
# (`droplets bench render` here: equal at 10, mesh 1.35x faster at 100, 3x at 1000).
MESH_ABOVE = 64
# Low-poly sphere per droplet: rings x segments (144 triangles), flat-shaded. Smooth vertex
# normals were tried: on a dielectric they disagree with the geometry, paths get trapped
# bouncing inside and frames took 2.4x longer. At the sizes where the mesh is used a droplet
# spans a few pixels, so the facets do not show.
MESH_RINGS, MESH_SEGMENTS = 6, 12


def droplet_geometry(shot: Shot, pool_size: int) -> str:
    choice = shot.render.droplet_geometry
    if choice == "auto":  # the caps follow the simulation's shape state; spheres/mesh are round
        return "caps"
    return choice


def unit_sphere(rings: int = MESH_RINGS, segments: int = MESH_SEGMENTS) -> tuple[np.ndarray, np.ndarray]:
    """Unit sphere vertices (V, 3) and outward-facing triangles (F, 3)."""
    theta = np.linspace(0, np.pi, rings + 1)
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    verts = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    faces = []
    for r in range(rings):
        for k in range(segments):
            a, b = r * segments + k, r * segments + (k + 1) % segments
            c, d = a + segments, b + segments
            faces += [(a, c, b), (b, c, d)]
    return verts, np.array(faces, dtype=np.uint32)


def droplet_mesh(pool_size: int) -> mi.Mesh:
    """One mesh of `pool_size` unit spheres (positions set per frame), flat-shaded."""
    unit, tris = unit_sphere()
    mesh = mi.Mesh(DROPS_MESH_ID, len(unit) * pool_size, len(tris) * pool_size)
    params = mi.traverse(mesh)
    offsets = (np.arange(pool_size, dtype=np.uint32) * len(unit))[:, None, None]
    params["faces"] = mi.UInt32((tris[None] + offsets).ravel())
    params["vertex_positions"] = mi.Float(np.zeros(len(unit) * pool_size * 3, np.float32))
    params.update()
    return mesh


def mesh_positions(frame: FrameData, pool_size: int, parked: np.ndarray) -> np.ndarray:
    """Flat float32 vertex positions of the pool: the frame's droplets, then parked ones."""
    unit, _ = unit_sphere()
    centres = np.empty((pool_size, 3))
    radii = np.full(pool_size, PARK_RADIUS)
    centres[:] = parked
    n = len(frame.radii)
    centres[:n], radii[:n] = frame.centres, frame.radii
    return (centres[:, None, :] + radii[:, None, None] * unit[None]).astype(np.float32).ravel()


# --- the caps pool: one merged mesh of droplet caps shaped by the simulation's state ----------
#
# Each droplet is the part of its drop above the surface only (model.md 5): a spherical cap of
# the shot's contact angle on a unit contact radius, in the drop's own frame (x along the heading,
# y across, z along the surface normal), stretched along x by sqrt(e) and shrunk along y by
# 1 / sqrt(e) (e = elongation; footprint area and height kept, so volume kept), its rear (x < 0)
# narrowed by s(u) = 1 - CAP_REAR_TAPER (1 - 1/e) u^2 (u = x / half-length; quadratic so the
# sides stay smooth through the middle) and y renormalised so the volume stays the cap's. The
# mesh is closed by a flat base disc: a dielectric must be a closed surface for rays that enter
# the water to leave it.
#
# The base sits CAP_BASE_BELOW under the surface plane, not on or above it (measured, see
# tests/render/test_shapes.py and the close-up in the issue): on the plane, the base and the
# surface rectangle are coplanar and which one a ray meets is a coin toss; above it, a ray leaving
# the water through the base is spawned Mitsuba's ray epsilon (about 1e-4 m at these coordinates)
# beyond it, so past the surface it should land on, and is lost: both give a dark, noisy
# footprint. A hair below, the surface lies inside the water exactly as it does inside the
# analytic sphere: rays in the water meet the surface first and the base is never reached. The
# whole cap moves down with it (1e-5 m, far below a pixel: the contact line shrinks by
# 1e-5 / tan(theta)).
CAP_BASE_BELOW = 1e-5
CAP_REAR_TAPER = 0.6


@dataclass(frozen=True)
class CapTessellation:
    rings: int
    segments: int
    smooth: bool
    """Interpolated vertex normals of the smooth shape (else flat facets)."""

    @property
    def triangles(self) -> int:
        return 2 * self.rings * self.segments


# 8 rings x 24 segments (384 triangles a drop, half of them for the cap's top) with smooth vertex
# normals: no facets at any framing (`droplets bench render` measures it against flat facets and
# finer tessellations; the old sphere mesh's trapped paths came from normals disagreeing with a
# coarse closed sphere (144 triangles), measured not to happen here, see there).
CAP_TESSELLATION = CapTessellation(rings=8, segments=24, smooth=True)

# Tessellation by on-screen size (issue 9): the merged mesh's BVH is rebuilt every frame and its
# cost scales with triangles, so small drops get few. A level serves drops whose footprint spans
# up to `pixels` across: there its silhouette polygon (k segments) strays from the circle by
# d / 2 (1 - cos(pi / k)) <= 0.5 px, under a pixel; smooth vertex normals on every level, so no
# facets shade at any framing. Above the last level: CAP_CLOSE_UP.
CAP_LEVELS = (
    (3.7, CapTessellation(rings=2, segments=6, smooth=True)),
    (13.0, CapTessellation(rings=3, segments=8, smooth=True)),
    (29.0, CapTessellation(rings=4, segments=12, smooth=True)),
    (116.0, CAP_TESSELLATION),
)
CAP_CLOSE_UP = CapTessellation(rings=16, segments=48, smooth=True)
# The pool's topology is fixed for a batch, so one level serves all its drops: the one of this
# percentile of the first frame's drop sizes (the few larger drops keep smooth normals).
CAP_SIZE_PERCENTILE = 90.0


def cap_tessellation(pixels: float) -> CapTessellation:
    """The caps' tessellation for drops whose footprint spans `pixels` across on screen."""
    for limit, tess in CAP_LEVELS:
        if pixels <= limit:
            return tess
    return CAP_CLOSE_UP


def drop_pixels(shot: Shot, frame: FrameData) -> np.ndarray:
    """(n,) on-screen length in pixels of each drop's footprint (its long axis, 2 a sqrt(e)),
    from the camera's placement, field of view (across x) and resolution; pinhole projection."""
    if len(frame.radii) == 0:
        return np.zeros(0)
    a, feet, e, _ = cap_frames(shot, frame)
    place = camera_placement(shot)
    view = place.target - place.origin
    view = view / np.linalg.norm(view)
    depth = np.maximum((feet - place.origin) @ view, 1e-6)
    focal = shot.render.resolution[0] / 2 / math.tan(math.radians(shot.camera.fov) / 2)
    return 2 * a * np.sqrt(e) * focal / depth


def scene_cap_tessellation(shot: Shot, first: FrameData) -> CapTessellation:
    """The caps pool's tessellation for a batch whose first frame is `first` (no drops: the
    default level)."""
    pixels = drop_pixels(shot, first)
    if len(pixels) == 0:
        return CAP_TESSELLATION
    return cap_tessellation(float(np.percentile(pixels, CAP_SIZE_PERCENTILE)))


def mesh_cap_tessellation(params, pool_size: int) -> CapTessellation:
    """The tessellation a loaded caps pool was built with, read back from its buffers: per cap
    V = (rings + 1) segments + 2 vertices and F = 2 rings segments triangles."""
    nv = dr_width(params[f"{DROPS_MESH_ID}.vertex_positions"]) // 3 // pool_size
    nf = dr_width(params[f"{DROPS_MESH_ID}.faces"]) // 3 // pool_size
    segments = nv - 2 - nf // 2
    normals = f"{DROPS_MESH_ID}.vertex_normals"
    return CapTessellation(nf // 2 // segments, segments, normals in params and dr_width(params[normals]) > 0)


def dr_width(array) -> int:
    import drjit as dr

    return int(dr.width(array))


@dataclass(frozen=True)
class CapTemplate:
    vertices: np.ndarray
    """(V, 3) unit-contact-radius cap (volume corrected to the analytic cap's), base disc last."""
    normals: np.ndarray
    """(V, 3) outward normals of the smooth cap (the base's point down)."""
    faces: np.ndarray
    """(F, 3) outward-facing triangles."""
    rear_moment: float
    """M: the fraction of the volume the rear taper s(u) = 1 - u^2 (u < 0) removes; the taper
    beta u^2 removes beta M, exactly (the volume is linear in the per-vertex y scales)."""


def _mesh_volume(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Enclosed volume of closed meshes (..., V, 3) sharing one triangle list (divergence theorem)."""
    v0, v1, v2 = (vertices[..., faces[:, k], :] for k in range(3))
    return np.einsum("...i,...i->...", v0, np.cross(v1, v2)).sum(-1) / 6.0


def _rear_taper(u: np.ndarray, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """s(u) = 1 - beta u^2 for u < 0 (1 ahead) and ds/du (in u's dtype)."""
    rear = np.minimum(u, u.dtype.type(0))
    return 1 - beta * rear * rear, -2 * beta * rear


_TEMPLATES: dict[tuple, CapTemplate] = {}


def cap_template(contact_angle: float, tess: CapTessellation | None = None) -> CapTemplate:
    tess = CAP_TESSELLATION if tess is None else tess
    key = (float(contact_angle), tess.rings, tess.segments)
    if key in _TEMPLATES:
        return _TEMPLATES[key]
    th = math.radians(contact_angle)
    big_r = 1.0 / math.sin(th)
    centre_z = -big_r * math.cos(th)
    rings, segs = tess.rings, tess.segments
    alpha = th * np.arange(1, rings + 1) / rings
    phi = 2 * np.pi * np.arange(segs) / segs
    al, ph = np.meshgrid(alpha, phi, indexing="ij")
    ring_pts = np.stack(
        [big_r * np.sin(al) * np.cos(ph), big_r * np.sin(al) * np.sin(ph), big_r * np.cos(al) + centre_z], -1
    ).reshape(-1, 3)
    ring_pts[-segs:, 2] = 0.0  # the rim exactly on the base plane
    apex = np.array([[0.0, 0.0, big_r + centre_z]])
    rim = ring_pts[-segs:].copy()  # the base's own copy of the rim (its normals point down)
    verts = np.concatenate([apex, ring_pts, rim, [[0.0, 0.0, 0.0]]])
    normals = (verts - [0.0, 0.0, centre_z]) / big_r
    normals[1 + rings * segs :] = [0.0, 0.0, -1.0]
    faces = []
    ring = lambda r, k: 1 + r * segs + k % segs  # noqa: E731
    for k in range(segs):
        faces.append((0, ring(0, k), ring(0, k + 1)))
    for r in range(rings - 1):
        for k in range(segs):
            a, b, c, d = ring(r, k), ring(r, k + 1), ring(r + 1, k), ring(r + 1, k + 1)
            faces += [(a, c, b), (b, c, d)]
    base0, centre = 1 + rings * segs, len(verts) - 1
    for k in range(segs):
        faces.append((centre, base0 + (k + 1) % segs, base0 + k))
    faces = np.array(faces, dtype=np.uint32)
    # Scale the footprint so the faceted cap holds the analytic cap's volume (its polygons lie
    # inside the circles; about 1% at 24 segments).
    exact = math.pi * (big_r * (1 - math.cos(th))) ** 2 * (3 * big_r - big_r * (1 - math.cos(th))) / 3
    verts[:, :2] *= math.sqrt(exact / _mesh_volume(verts, faces))
    half = np.abs(verts[:, 0]).max()
    tapered = verts.copy()
    tapered[:, 1] *= _rear_taper(verts[:, 0] / half, np.float64(1.0))[0]
    moment = 1.0 - _mesh_volume(tapered, faces) / exact
    template = CapTemplate(verts, normals, faces, float(moment))
    _TEMPLATES[key] = template
    return template


def caps_mesh(shot: Shot, pool_size: int, tess: CapTessellation | None = None) -> mi.Mesh:
    """One mesh of `pool_size` caps (positions, and normals when smooth, set per frame)."""
    tess = CAP_TESSELLATION if tess is None else tess
    t = cap_template(shot.droplets.contact_angle, tess)
    nv = len(t.vertices)
    mesh = mi.Mesh(DROPS_MESH_ID, nv * pool_size, len(t.faces) * pool_size, has_vertex_normals=tess.smooth)
    params = mi.traverse(mesh)
    offsets = (np.arange(pool_size, dtype=np.uint32) * nv)[:, None, None]
    set_buffer(params, "faces", (t.faces[None] + offsets).ravel())
    set_buffer(params, "vertex_positions", np.zeros(nv * pool_size * 3, np.float32))
    if tess.smooth:
        set_buffer(params, "vertex_normals", np.tile(np.float32([0, 0, 1]), nv * pool_size))
    params.update()
    return mesh


def set_buffer(params, key: str, array: np.ndarray) -> None:
    """A mesh buffer from numpy in its own type (mi.Float is a Python float in scalar variants)."""
    params[key] = type(params[key])(array)


def cap_frames(shot: Shot, frame: FrameData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per drop: contact radius a (n,), footprint centre (n, 3), elongation (n,) and its frame
    (n, 3, 3): rows x (heading in the surface's plane), y (across), z (the surface normal).
    A FrameData of spheres alone gives round caps (a = R sin theta)."""
    x_axis, _, normal = (_vec(v) for v in surface_frame(shot.surface.tilt))
    n = len(frame.radii)
    th = math.radians(shot.droplets.contact_angle)
    if frame.contact_radii is not None:
        a = _vec(frame.contact_radii).reshape(n)
        feet = _vec(frame.feet).reshape(n, 3)
    else:
        radii = _vec(frame.radii).reshape(n)
        a = radii * math.sin(th)
        feet = _vec(frame.centres).reshape(n, 3) + (radii * math.cos(th))[:, None] * normal
    e = np.ones(n) if frame.elongation is None else np.maximum(_vec(frame.elongation).reshape(n), 1.0)
    heading = np.tile(x_axis, (n, 1)) if frame.heading is None else _vec(frame.heading).reshape(n, 3)
    heading = heading - (heading @ normal)[:, None] * normal
    length = np.linalg.norm(heading, axis=-1, keepdims=True)
    heading = np.where(length > 1e-9, heading / np.maximum(length, 1e-12), x_axis)
    across = np.cross(normal, heading)
    axes = np.stack([heading, across, np.broadcast_to(normal, (n, 3))], axis=1)
    return a, feet, e, axes


def caps_positions(
    shot: Shot, frame: FrameData, pool_size: int, tess: CapTessellation | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Flat float32 vertex positions and normals of the caps pool: the frame's drops, then
    parked ones (tiny, behind the surface)."""
    t = cap_template(shot.droplets.contact_angle, tess)
    a, feet, e, axes = cap_frames(shot, frame)
    n = len(a)
    if n > pool_size:
        raise ValueError(f"{n} droplets do not fit a pool of {pool_size} caps")
    park = _vec(park_centre(shot))
    all_a = np.full(pool_size, PARK_RADIUS)
    all_a[:n] = a
    all_feet = np.empty((pool_size, 3))
    all_feet[:] = park
    all_feet[:n] = feet
    all_e = np.ones(pool_size)
    all_e[:n] = e
    all_axes = np.empty((pool_size, 3, 3))
    all_axes[:] = cap_frames(shot, FrameData(park[None], np.ones(1), None, None))[3][0]
    all_axes[:n] = axes
    # Local shape (drop, vertex): x' = sqrt(e) x, y' = c s(u) y / sqrt(e), z' = z (times a), in
    # float32 (1e-8 m at these coordinates; float64 takes twice as long for 10000 drops).
    f32 = np.float32
    root = np.sqrt(all_e).astype(f32)[:, None]
    beta = (CAP_REAR_TAPER * (1.0 - 1.0 / all_e)).astype(f32)[:, None]
    keep = f32(1.0) / (f32(1.0) - beta * f32(t.rear_moment))  # the renormalisation c: volume kept
    half = f32(np.abs(t.vertices[:, 0]).max())
    x, y, z = (t.vertices[None, :, k].astype(f32) for k in range(3))
    all_a, all_axes, all_feet = all_a.astype(f32), all_axes.astype(f32), all_feet.astype(f32)
    s, ds = _rear_taper(x / half, beta)
    g = keep * s / root
    scale = all_a[:, None]
    local = ((scale * root) * x, (scale * g) * y, scale * z - CAP_BASE_BELOW)
    positions = _to_world(local, all_axes, all_feet)
    normals = np.zeros(0, np.float32)
    if (CAP_TESSELLATION if tess is None else tess).smooth:
        # Normals map by the inverse transpose of the deformation's Jacobian.
        nx, ny, nz = (t.normals[None, :, k].astype(f32) for k in range(3))
        dg = keep * ds / (half * root)
        ln = [nx / root - dg * y * ny / (root * g), ny / g, np.broadcast_to(nz, g.shape)]
        inv = 1.0 / np.sqrt(ln[0] * ln[0] + ln[1] * ln[1] + ln[2] * ln[2])
        normals = _to_world([c * inv for c in ln], all_axes, None)
    return positions, normals


def _to_world(local, axes: np.ndarray, origin: np.ndarray | None) -> np.ndarray:
    """Flat float32 (drop, vertex, xyz) of local components (3 x (drop, vertex)) in the drops'
    frames (drop, 3 rows, 3), plus origin (drop, 3): component by component (einsum is 5x slower)."""
    out = np.empty(local[0].shape + (3,), np.float32)
    for j in range(3):
        acc = local[0] * axes[:, None, 0, j] + local[1] * axes[:, None, 1, j] + local[2] * axes[:, None, 2, j]
        out[..., j] = acc if origin is None else acc + origin[:, None, j]
    return out.ravel()
