"""Per-frame in-place updates of one loaded scene (platform.md: never reload per frame).

`FrameUpdater` moves the droplet pool (sphere transforms, or the merged mesh's vertex positions,
and the caps mesh's normals)
and swaps the trail-driven roughness and base-colour data through `mi.traverse` /
`params.update()`: data, not code, so nothing recompiles after frame 1.
"""

from __future__ import annotations

import mitsuba as mi

from ..config import Shot
from .frame import FrameData
from .scene import (
    DROPS_MESH_ID,
    PARK_RADIUS,
    SURFACE_ID,
    caps_positions,
    drop_key,
    droplet_geometry,
    mesh_cap_tessellation,
    mesh_positions,
    park_centre,
    scalar_transform,
    set_buffer,
    sphere_matrix,
    to_mitsuba_rows,
)

ROUGHNESS_KEY = f"{SURFACE_ID}.bsdf.nested_bsdf.roughness.data"
BASE_COLOR_KEY = f"{SURFACE_ID}.bsdf.nested_bsdf.base_color.data"
COAT_KEY = f"{SURFACE_ID}.bsdf.nested_bsdf.clearcoat.data"  # the water film; only when trail.wet_coat > 0
TINT_KEY = f"{SURFACE_ID}.bsdf.nested_bsdf.spec_tint.data"  # porous ground only (trail.wet_model)
FILM_KEY = f"{SURFACE_ID}.bsdf.weight.data"  # pane: where the glass is wet (trail.pane_film)
FILM_NORMALS_KEY = f"{SURFACE_ID}.bsdf.bsdf_1.normalmap.data"


class FrameUpdater:
    """Moves the pool spheres and swaps the trail maps of a loaded scene, in place."""

    def __init__(self, shot: Shot, scene: mi.Scene, pool_size: int):
        self.shot = shot
        self.params = mi.traverse(scene)
        self.pool_size = pool_size
        self.geometry = droplet_geometry(shot, pool_size)
        self._park_centre = park_centre(shot)
        self._parked = sphere_matrix(self._park_centre, PARK_RADIUS)
        self._placed = pool_size  # force every sphere to be written on the first update
        merged = self.geometry in ("mesh", "caps")
        drops = f"{DROPS_MESH_ID}.vertex_positions" if merged else f"{drop_key(0)}.to_world"
        self.coat = shot.trail.wet_coat > 0
        coat = (COAT_KEY,) if self.coat else ()
        # A pane (thin glass) has no roughness, base colour or coat: those keys are skipped there.
        tint = (TINT_KEY,) if shot.trail.wet_model == "porous" else ()
        film = (FILM_KEY, FILM_NORMALS_KEY) if shot.surface.material == "pane" and shot.trail.pane_film > 0 else ()
        surface_keys = (ROUGHNESS_KEY, BASE_COLOR_KEY, *coat, *tint, *film)
        self.surface_keys = {k for k in surface_keys if k in self.params}
        required = surface_keys if shot.surface.material == "opaque" else ()
        for key in (*required, *((drops,) if pool_size else ())):
            if key not in self.params:
                raise KeyError(f"scene has no parameter {key!r}")
        # The caps pool's tessellation (chosen by drop size when the scene was built), read back.
        self.tess = mesh_cap_tessellation(self.params, pool_size) if self.geometry == "caps" and pool_size else None

    def update(self, frame: FrameData) -> None:
        n = len(frame.radii)
        if n > self.pool_size:
            raise ValueError(f"{n} droplets do not fit a pool of {self.pool_size} spheres")
        p = self.params
        if self.geometry == "caps":
            if self.pool_size:
                # Positions and normals are data: the BVH is rebuilt, no kernel recompiles.
                positions, normals = caps_positions(self.shot, frame, self.pool_size, self.tess)
                set_buffer(p, f"{DROPS_MESH_ID}.vertex_positions", positions)
                if len(normals):
                    set_buffer(p, f"{DROPS_MESH_ID}.vertex_normals", normals)
        elif self.geometry == "mesh" and self.pool_size:
            # Moving vertices is data, not code: the BVH is rebuilt, no kernel recompiles.
            p[f"{DROPS_MESH_ID}.vertex_positions"] = mi.Float(
                mesh_positions(frame, self.pool_size, self._park_centre)
            )
        else:
            for i in range(n):
                p[f"{drop_key(i)}.to_world"] = scalar_transform(sphere_matrix(frame.centres[i], frame.radii[i]))
            # Only spheres that were placed last frame need parking again.
            for i in range(n, max(self._placed, n)):
                p[f"{drop_key(i)}.to_world"] = scalar_transform(self._parked)
        self._placed = n
        if ROUGHNESS_KEY in self.surface_keys:
            p[ROUGHNESS_KEY] = mi.TensorXf(to_mitsuba_rows(frame.roughness))
        if BASE_COLOR_KEY in self.surface_keys:
            p[BASE_COLOR_KEY] = mi.TensorXf(to_mitsuba_rows(frame.base_color))
        if COAT_KEY in self.surface_keys and frame.coat is not None:
            p[COAT_KEY] = mi.TensorXf(to_mitsuba_rows(frame.coat))
        if FILM_KEY in self.surface_keys and frame.film is not None:
            p[FILM_KEY] = mi.TensorXf(to_mitsuba_rows(frame.film))
            p[FILM_NORMALS_KEY] = mi.TensorXf(to_mitsuba_rows(frame.film_normals))
        if TINT_KEY in self.surface_keys and frame.spec_tint is not None:
            p[TINT_KEY] = mi.TensorXf(to_mitsuba_rows(frame.spec_tint))
        p.update()
