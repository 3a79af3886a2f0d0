"""Geometry both stages share: where the surface lies in the world, and a droplet's cap shape.

Surface frame (model.md section 1): the surface is centred at the origin, +u along world +x,
+v up the slope, tilted about x from a floor (normal +z) to a wall facing -y.

Droplet size, shape and mass (model.md section 5): a resting drop is a spherical cap.
For contact radius a and contact angle theta: sphere radius R = a / sin(theta), cap height
h = R (1 - cos theta), volume V = pi h^2 (3R - h) / 3, mass m = rho V. The render draws a
sphere of radius R whose centre sits R cos(theta) below the surface. Works on floats and arrays.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

WATER_DENSITY = 1000.0  # kg / m^3
AIR_DENSITY = 1.2  # kg / m^3 (the drag on a drop in wind, model.md 4.10)


def surface_frame(tilt_degrees: float) -> tuple[tuple[float, float, float], ...]:
    """World directions (X, V, N') of +u, +v (up the slope) and the outward surface normal.

    The surface is centred at the origin; u runs along world +x; tilt rotates it about x from
    horizontal (normal +z) to a wall facing -y (normal -y), so a camera on -y sees a wall.
    """
    t = math.radians(tilt_degrees)
    x_axis = (1.0, 0.0, 0.0)
    v_axis = (0.0, math.cos(t), math.sin(t))
    normal = (0.0, -math.sin(t), math.cos(t))
    return x_axis, v_axis, normal


# The default camera (no camera.position) stands on the surface normal and frames the surface with
# this margin (render/scene.py camera_placement places it; config.py checks it can).
FRAME_MARGIN = 1.06
# What the camera sees along its view axis, metres (the render's near and far clip).
CAMERA_NEAR = 1e-3
CAMERA_FAR = 1e3


def default_view_direction(tilt_degrees: float) -> tuple[float, float, float]:
    """The unit view direction of the default camera: straight at the surface, against N'."""
    _, _, normal = surface_frame(tilt_degrees)
    return (-normal[0], -normal[1], -normal[2])


def default_camera_distance(size: tuple[float, float], fov_degrees: float, resolution: tuple[int, int],
                            framing: str) -> float:
    """Metres from the surface centre to the default camera: `fit` shows all of a W x H surface
    through a horizontal fov on a frame of this aspect, `fill` lets the tighter side fill it."""
    tan_x = math.tan(math.radians(fov_degrees) / 2)
    tan_y = tan_x * resolution[1] / resolution[0]
    w, h = size
    if framing == "fill":
        return min(w / 2 / tan_x, h / 2 / tan_y) / FRAME_MARGIN
    return FRAME_MARGIN * max(w / 2 / tan_x, h / 2 / tan_y)


def surface_point(surface: Any, uv: Any) -> np.ndarray:
    """World positions (n, 3), metres, of surface coordinates uv (n, 2) on the centred surface
    (`surface`: the shot's [surface] section, for its tilt and size)."""
    x_axis, v_axis, _ = (np.asarray(a) for a in surface_frame(surface.tilt))
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    w, h = surface.size
    return ((uv[:, :1] - 0.5) * w) * x_axis + ((uv[:, 1:] - 0.5) * h) * v_axis


def sphere_radius(contact_radius, contact_angle_deg):
    return contact_radius / np.sin(np.radians(contact_angle_deg))


def cap_height(contact_radius, contact_angle_deg):
    return sphere_radius(contact_radius, contact_angle_deg) * (1.0 - np.cos(np.radians(contact_angle_deg)))


def cap_volume(contact_radius, contact_angle_deg):
    big_r = sphere_radius(contact_radius, contact_angle_deg)
    h = cap_height(contact_radius, contact_angle_deg)
    return np.pi * h * h * (3.0 * big_r - h) / 3.0


def droplet_mass(contact_radius, contact_angle_deg, density: float = WATER_DENSITY):
    return density * cap_volume(contact_radius, contact_angle_deg)


def centre_depth(contact_radius, contact_angle_deg):
    """How far below the surface the sphere's centre sits, R cos(theta) (negative above 90 deg)."""
    return sphere_radius(contact_radius, contact_angle_deg) * np.cos(np.radians(contact_angle_deg))


def contact_radius_from_mass(mass, contact_angle_deg, density: float = WATER_DENSITY):
    """Inverse of droplet_mass: the contact radius a of a resting cap of this mass (volume scales
    as a^3 at a fixed contact angle)."""
    unit = cap_volume(1.0, contact_angle_deg)
    return np.cbrt(np.asarray(mass) / (density * unit))
