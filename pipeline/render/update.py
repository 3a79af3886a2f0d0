"""Per-frame in-place updates of one loaded scene (platform.md: never reload per frame).

`FrameUpdater` moves the drop pool (through the shot's geometry, `geometries`) and swaps the
trail-driven roughness, base-colour and coat data (a pane: its water film's) through `mi.traverse` /
`params.update()`: data, not code, so nothing recompiles after frame 1. An update is staged in numpy first
(`stage`, which the renderer runs on its I/O thread while the previous frame renders), then
applied to the scene (`apply`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import mitsuba as mi
import numpy as np

from ..config import Shot
from .frame import FrameData
from .geometries import geometry_for
from .plugins import to_mitsuba_rows
from .scene import SURFACE_ID

ROUGHNESS_KEY = f"{SURFACE_ID}.bsdf.nested_bsdf.roughness.data"
BASE_COLOR_KEY = f"{SURFACE_ID}.bsdf.nested_bsdf.base_color.data"
COAT_KEY = f"{SURFACE_ID}.bsdf.nested_bsdf.clearcoat.data"  # the water film; only when trail.wet_coat > 0
TINT_KEY = f"{SURFACE_ID}.bsdf.nested_bsdf.spec_tint.data"  # porous ground only (trail.wet_model)
# pane: the water film's (coverage, dh/du, dh/dv) of the wetglass BSDF (trail.pane_film), directly
# on the surface or under the normal map of patterned glass.
FILM_KEY = f"{SURFACE_ID}.bsdf.film.data"
FILM_KEY_RELIEF = f"{SURFACE_ID}.bsdf.nested_bsdf.film.data"


@dataclass(frozen=True)
class Staged:
    """One frame's update, computed and laid out in Mitsuba's row order, not yet applied."""

    pool: Any
    """What the geometry's `stage` returned."""
    maps: dict[str, np.ndarray]
    """Parameter key -> float32 data (rows flipped for Mitsuba, contiguous)."""


class FrameUpdater:
    """Moves the pool's drops and swaps the trail maps of a loaded scene, in place."""

    def __init__(self, shot: Shot, scene: mi.Scene, pool_size: int):
        self.shot = shot
        self.params = mi.traverse(scene)
        self.pool_size = pool_size
        self.geometry = geometry_for(shot)
        self.coat = shot.trail.wet_coat > 0
        coat = (COAT_KEY,) if self.coat else ()
        # A pane (thin glass) has no roughness, base colour or coat: those keys are skipped there.
        tint = (TINT_KEY,) if shot.trail.wet_model == "porous" else ()
        wet_pane = shot.surface.material == "pane" and shot.trail.pane_film > 0
        film = (FILM_KEY, FILM_KEY_RELIEF) if wet_pane else ()
        surface_keys = (ROUGHNESS_KEY, BASE_COLOR_KEY, *coat, *tint, *film)
        self.surface_keys = {k for k in surface_keys if k in self.params}
        self.film_key = next((k for k in film if k in self.params), None)
        if wet_pane and self.film_key is None:
            raise KeyError(f"scene has no parameter {FILM_KEY!r} (a wet pane's film)")
        required = surface_keys if shot.surface.material == "opaque" else ()
        for key in required:
            if key not in self.params:
                raise KeyError(f"scene has no parameter {key!r}")
        self._pool = self.geometry.updater(shot, self.params, pool_size)
        self.seconds = {"update pool": 0.0, "upload maps": 0.0}
        """Time spent applying each part so far (`droplets bench render` prints them)."""

    def stage(self, frame: FrameData) -> Staged:
        """The frame's new pool data and maps, in numpy (safe on any thread)."""
        n = len(frame.radii)
        if n > self.pool_size:
            raise ValueError(f"{n} droplets do not fit a pool of {self.pool_size} drops")
        maps = {}
        if ROUGHNESS_KEY in self.surface_keys:
            maps[ROUGHNESS_KEY] = to_mitsuba_rows(frame.roughness)
        if BASE_COLOR_KEY in self.surface_keys:
            maps[BASE_COLOR_KEY] = to_mitsuba_rows(frame.base_color)
        if COAT_KEY in self.surface_keys and frame.coat is not None:
            maps[COAT_KEY] = to_mitsuba_rows(frame.coat)
        if self.film_key is not None and frame.film is not None:
            maps[self.film_key] = to_mitsuba_rows(frame.film)
        if TINT_KEY in self.surface_keys and frame.spec_tint is not None:
            maps[TINT_KEY] = to_mitsuba_rows(frame.spec_tint)
        return Staged(self._pool.stage(frame), maps)

    def apply(self, staged: Staged) -> None:
        """Hand a staged frame to the loaded scene."""
        start = time.perf_counter()
        p = self.params
        self._pool.apply(staged.pool)
        p.update()  # the pool's buffers (and the BVH over them) apart from the maps, so each is timed
        maps = time.perf_counter()
        for key, data in staged.maps.items():
            p[key] = mi.TensorXf(data)
        p.update()
        self.seconds["update pool"] += maps - start
        self.seconds["upload maps"] += time.perf_counter() - maps

    def update(self, frame: FrameData) -> None:
        self.apply(self.stage(frame))
