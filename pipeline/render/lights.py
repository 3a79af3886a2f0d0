"""The lights (model.md section 8): the studio window behind the camera with a dim sky, a
constant sky, an environment map, or Mitsuba's sunsky with an optional window fill."""

from __future__ import annotations

import math
from typing import Any

import mitsuba as mi
import numpy as np

from ..config import Shot
from ..io.images import read_image
from .camera import CameraPlacement, camera_placement, look_at_matrix
from .plugins import scalar_transform, vec

# The default window keeps at least this distance (metres) from what the camera looks at.
WINDOW_MIN_DISTANCE = 1.0


def window_centre(shot: Shot, camera: CameraPlacement) -> np.ndarray:
    """Default window: a softbox behind the photographer, a little above and to the left, so its
    mirror image falls on the surface (the glossy wet trails and droplets catch it) while the
    camera's frustum never shows it."""
    if shot.light.window_position is not None:
        return vec(shot.light.window_position)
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


def lights_dict(shot: Shot) -> dict[str, Any]:
    light = shot.light
    out: dict[str, Any] = {}
    camera = camera_placement(shot)
    if light.type == "studio":
        window = STUDIO_WINDOW_RADIANCE * light.radiance
        centre = window_centre(shot, camera)
        out["window"] = _area_light(centre, camera.target, light.window_size, window)
        if light.environment > 0:
            out["sky"] = {"type": "constant", "radiance": {"type": "rgb", "value": light.environment}}
            # Shadow rays pick a light in proportion to sampling_weight (Mitsuba: 1 each): every one
            # goes to the window, and the sky is left to BSDF sampling (weight 0; MIS then gives a
            # BSDF sample that reaches it weight 1: unbiased). Mitsuba samples a constant sky
            # uniformly over the sphere, half of it below the surface, where a BSDF's own sampling
            # (the cosine lobe of a rough wall, a glossy lobe) is the best strategy for constant
            # light. Measured (docs/rendering.md): the default shot's split 64 spp frame 0.81x the
            # RMSE of weighing the two by their irradiance. A window that gives no light leaves the
            # sky its weight (Mitsuba needs one light to pick).
            area = light.window_size[0] * light.window_size[1]
            solid_angle = min(area / float(np.sum((centre - camera.target) ** 2)), 2 * math.pi)
            window_weight = window * solid_angle
            out["window"]["emitter"]["sampling_weight"] = window_weight
            out["sky"]["sampling_weight"] = 0.0 if window_weight > 0 else math.pi * light.environment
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
