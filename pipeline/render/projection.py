"""The shot's camera as a pinhole projection in numpy (model.md section 9, the EXR frame): what
motion vectors and planar depth need, the same look_at and fov (along x) as the Mitsuba sensor."""

from __future__ import annotations

import math

import numpy as np

from ..config import Shot
from .camera import camera_placement, look_at_matrix


def camera_projection(shot: Shot) -> tuple[np.ndarray, float]:
    """(world -> camera 4x4, tan of half the horizontal fov). Camera space is the sensor's
    look_at frame: +x points left in the image, +y up, +z along the view."""
    place = camera_placement(shot)
    to_world = look_at_matrix(place.origin, place.target, place.up)
    return np.linalg.inv(to_world), math.tan(math.radians(shot.camera.fov) / 2)


def project(shot: Shot, points: np.ndarray) -> np.ndarray:
    """(n, 3) world points -> (n, 2) pixel coordinates (x right, y down, pixel centres at .5)."""
    matrix, tan_x = camera_projection(shot)
    width, height = shot.render.resolution
    q = (matrix[:3, :3] @ np.asarray(points, np.float64).reshape(-1, 3).T).T + matrix[:3, 3]
    x = (0.5 - q[:, 0] / (2 * q[:, 2] * tan_x)) * width
    y = (0.5 - q[:, 1] * (width / height) / (2 * q[:, 2] * tan_x)) * height
    return np.stack([x, y], axis=-1)


def planar_factor(shot: Shot) -> np.ndarray:
    """(H, W) cosine between each pixel centre's ray and the view axis: ray distance x this =
    distance along the view axis (planar depth). Within a pixel the cosine varies by far less
    than the depth's own noise, so the centre's stands for the pixel's samples."""
    _, tan_x = camera_projection(shot)
    width, height = shot.render.resolution
    sx = (np.arange(width) + 0.5) / width
    sy = (np.arange(height) + 0.5) / height
    dx = (0.5 - sx)[None, :] * 2 * tan_x
    dy = (0.5 - sy)[:, None] * 2 * tan_x * height / width
    return (1.0 / np.sqrt(dx * dx + dy * dy + 1.0)).astype(np.float32)
