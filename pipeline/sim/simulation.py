"""What every model's simulation shares (model.md sections 1, 3, 6, 7): the surface frame and
gravity in it, the wetness map and its stamping, the frame clock and the droplet frame table.

A model (`pipeline/sim/models/<name>.py`) subclasses `ModelSimulation`, sets `state` in its
`__init__` and `retired` (the drops that left) in `step_frame`; the interface the stage uses is
`step_frame() -> work`, `frame_arrays()`, `wetness` and `time`.
"""

from __future__ import annotations

from typing import ClassVar

import numba
import numpy as np

from ..config import Shot
from ..geometry import surface_frame, surface_point
from .state import DropletState
from .surface import Surface
from .trail import stamp_capsules, trail_shape

# OpenMP's threads wake fastest between the short parallel kernels of a frame (measured with the
# paper's model: omp 3.3e7, tbb 3.1e7, workqueue 1.6e7 droplet-substeps/s); numba takes the first
# it finds. Set here, where every model's simulation comes from, before any kernel runs.
numba.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]


def surface_axes(tilt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World directions (X, V, N') of +u, +v and the surface normal, as arrays."""
    x_axis, v_axis, normal = (np.asarray(a) for a in surface_frame(tilt))
    return x_axis, v_axis, normal


def local_gravity(shot: Shot) -> tuple[float, float, float]:
    """Gravity (m/s^2) in the surface frame: along (+u, +v, N')."""
    x_axis, v_axis, normal = surface_axes(shot.surface.tilt)
    g = np.asarray(shot.physics.gravity, dtype=np.float64)
    return float(g @ x_axis), float(g @ v_axis), float(g @ normal)


class ModelSimulation:
    """A shot's drops and trail, advanced one frame at a time.

    Frame 1 is the initial state (t = 0); frame f shows t = (f - 1) / fps.
    """

    model: ClassVar[str]
    """The `physics.model` name this simulation runs."""
    state: DropletState
    retired: DropletState | None
    """The drops that left during the last step (reported once, alive = False), or None."""

    def __init__(self, shot: Shot, surface: Surface):
        if shot.physics.model != self.model:
            raise ValueError(f"{type(self).__name__} runs model {self.model!r}, not {shot.physics.model!r}")
        self.shot = shot
        self.surface = surface
        self.frame = 1
        self.width, self.height = shot.surface.size
        self.wetness = np.zeros(trail_shape(shot.surface.size, shot.trail.resolution), dtype=np.float32)
        self._normals = np.ascontiguousarray(surface.normals)
        self.retired = None

    def wettability(self) -> np.ndarray | None:
        """The receding contact angle's field as (cos theta_r - mean) / sd (rows, cols, row 0 = v = 1),
        what a pane's residue settles on (model.md 4.13, 6); None for a model without one."""
        return None

    @property
    def time(self) -> float:
        return (self.frame - 1) / self.shot.shot.fps

    def _stamp(self, segments: np.ndarray, counts: np.ndarray) -> None:
        stamp_capsules(self.wetness, segments, counts, self.width, self.height, numba.get_num_threads())

    def _stamp_spots(self, x: np.ndarray, y: np.ndarray, radius: np.ndarray) -> None:
        """The wet spot under each drop where it appears."""
        spots = np.stack([x, y, x, y, radius], axis=-1)[:, None, :]
        self._stamp(spots, np.ones(len(x), dtype=np.int64))

    def step_frame(self) -> int:
        """Advance to the next frame; returns the number of drop-substeps computed."""
        raise NotImplementedError

    def frame_arrays(self) -> dict[str, np.ndarray]:
        """This frame's droplet table (model.md section 7, `io.simframes.FRAME_COLUMNS`): live drops,
        then those that just left."""
        # Appended, so copied: the table must not change when the state is stepped in place.
        none = self.state.select(np.zeros(len(self.state), dtype=bool))
        rows = self.state.append(self.retired if self.retired is not None else none)
        x_axis, v_axis, _ = surface_axes(self.shot.surface.tilt)
        uv = np.stack([rows.x / self.width, rows.y / self.height], axis=-1)
        return {
            "id": rows.id,
            "uv": uv,
            "position": surface_point(self.shot.surface, uv),
            "velocity": rows.vx[:, None] * x_axis + rows.vy[:, None] * v_axis,
            "radius": rows.radius,
            "mass": rows.mass,
            "alive": rows.alive,
            **self.extra_columns(rows, x_axis, v_axis),
        }

    def extra_columns(self, rows: DropletState, x_axis: np.ndarray, v_axis: np.ndarray) -> dict[str, np.ndarray]:
        """The model's own columns of the frame table (`io.simframes.OPTIONAL_FRAME_COLUMNS`)."""
        return {}
