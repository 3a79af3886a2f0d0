"""Droplet size, shape and mass (model.md section 5): a resting drop is a spherical cap.

For contact radius a and contact angle theta: sphere radius R = a / sin(theta), cap height
h = R (1 - cos theta), volume V = pi h^2 (3R - h) / 3, mass m = rho V. The render draws a
sphere of radius R whose centre sits R cos(theta) below the surface. Works on floats and arrays.
"""

from __future__ import annotations

import numpy as np

WATER_DENSITY = 1000.0  # kg / m^3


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
