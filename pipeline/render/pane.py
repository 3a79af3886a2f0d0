"""A glass pane (surface.material = "pane") and the backplate seen through it: thin dielectric
glass, under the surface's normal map when it has relief, and an emitting image behind it."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..config import Shot
from ..geometry import surface_frame
from ..io.images import read_image
from ..io.simframes import SurfaceMaps
from .camera import camera_placement
from .frame import FrameData, wet_pane_ior
from .plugins import AIR_IOR, bitmap, scalar_transform, vec

BACKGROUND_ID = "background"
# The default backplate overfills the view through the pane by this factor (thin-lens blur and
# parallax at the edges must not show its border).
BACKGROUND_MARGIN = 1.25


def pane_bsdf(shot: Shot, surface: SurfaceMaps, first: FrameData | None = None) -> dict[str, Any]:
    """A thin glass sheet: Mitsuba's `thindielectric` (both faces, straight-through transmission,
    the multiply reflected Fresnel of a slab), under `normalmap` when the surface has relief, so
    patterned glass shows its pattern in the reflections. Where the trail map is wet (trail.pane_film)
    it blends to wet glass: the reflectance of air|water|glass (frame.wet_pane_ior) under the film's
    own surface normals, so a runner's track shows in the reflections."""
    glass: dict[str, Any] = {"type": "thindielectric", "int_ior": shot.surface.pane_ior, "ext_ior": AIR_IOR}
    encoded = np.asarray(surface.normal_map)
    if not np.allclose(encoded[..., :2], 0.5, atol=1e-4):  # relief: patterned glass
        glass = {"type": "normalmap", "normalmap": bitmap(encoded, raw=True), "bsdf": glass}
    if first is None or first.film is None:
        return glass
    wet = {"type": "thindielectric", "int_ior": wet_pane_ior(shot.surface.pane_ior), "ext_ior": AIR_IOR}
    return {
        "type": "blendbsdf",
        "weight": bitmap(first.film, raw=True),
        "bsdf_0": glass,
        "bsdf_1": {"type": "normalmap", "normalmap": bitmap(first.film_normals, raw=True), "bsdf": wet},
    }


def background_matrix(shot: Shot, aspect: float) -> np.ndarray:
    """4x4 to_world of the backplate rectangle: `distance` behind the pane (away from the camera),
    facing it (local z = the surface normal), centred where the view axis meets its plane, local
    x along +u and y along +v (image up = up the slope); `aspect` = image height / width."""
    x_axis, v_axis, normal = (vec(a) for a in surface_frame(shot.surface.tilt))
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


def background_dict(shot: Shot) -> dict[str, Any]:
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
        "emitter": {"type": "area", "radiance": bitmap(pixels, raw=False)},
        "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}},
    }
