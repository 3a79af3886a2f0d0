"""Per-frame in-place updates of one loaded scene (platform.md: never reload per frame).

`FrameUpdater` moves the drop pool (through the shot's geometry, `geometries`) and swaps the
trail-driven roughness, base-colour and coat data through `mi.traverse` / `params.update()`:
data, not code, so nothing recompiles after frame 1.
"""

from __future__ import annotations

import time

import mitsuba as mi

from ..config import Shot
from .frame import FrameData
from .geometries import geometry_for
from .plugins import to_mitsuba_rows
from .scene import SURFACE_ID

ROUGHNESS_KEY = f"{SURFACE_ID}.bsdf.nested_bsdf.roughness.data"
BASE_COLOR_KEY = f"{SURFACE_ID}.bsdf.nested_bsdf.base_color.data"
COAT_KEY = f"{SURFACE_ID}.bsdf.nested_bsdf.clearcoat.data"  # the water film; only when trail.wet_coat > 0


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
        surface_keys = (ROUGHNESS_KEY, BASE_COLOR_KEY, *coat)
        self.surface_keys = {k for k in surface_keys if k in self.params}
        required = surface_keys if shot.surface.material == "opaque" else ()
        for key in required:
            if key not in self.params:
                raise KeyError(f"scene has no parameter {key!r}")
        self._move_pool = self.geometry.updater(shot, self.params, pool_size)
        self.seconds = {"update pool": 0.0, "upload maps": 0.0}
        """Time spent in each step so far (`droplets bench render` prints them)."""

    def update(self, frame: FrameData) -> None:
        n = len(frame.radii)
        if n > self.pool_size:
            raise ValueError(f"{n} droplets do not fit a pool of {self.pool_size} drops")
        start = time.perf_counter()
        p = self.params
        self._move_pool(frame)
        p.update()  # the pool's buffers (and the BVH over them) apart from the maps, so each is timed
        maps = time.perf_counter()
        if ROUGHNESS_KEY in self.surface_keys:
            p[ROUGHNESS_KEY] = mi.TensorXf(to_mitsuba_rows(frame.roughness))
        if BASE_COLOR_KEY in self.surface_keys:
            p[BASE_COLOR_KEY] = mi.TensorXf(to_mitsuba_rows(frame.base_color))
        if COAT_KEY in self.surface_keys and frame.coat is not None:
            p[COAT_KEY] = mi.TensorXf(to_mitsuba_rows(frame.coat))
        p.update()
        end = time.perf_counter()
        self.seconds["update pool"] += maps - start
        self.seconds["upload maps"] += end - maps
