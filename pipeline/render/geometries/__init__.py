"""Drop geometries, each a module registered by name here and nowhere else (model.md 5):
`caps` (the default), `spheres`, `mesh`. A geometry builds its pool into the scene dict and
updates it in place per frame; geometries do not import each other (tests/test_layout.py).
"""

from __future__ import annotations

from ...config import Shot
from .base import DropSizes, Geometry
from .caps import Caps
from .mesh import Mesh
from .spheres import Spheres

__all__ = ["DropSizes", "GEOMETRIES", "Geometry", "geometry_for"]

GEOMETRIES: dict[str, Geometry] = {g.name: g for g in (Caps(), Spheres(), Mesh())}
# `render.droplet_geometry = "auto"`: the caps follow the simulation's shape state (spheres and
# mesh are round).
AUTO = "caps"


def geometry_for(shot: Shot) -> Geometry:
    choice = shot.render.droplet_geometry
    return GEOMETRIES[AUTO if choice == "auto" else choice]
