"""What every model's simulation shares (model.md sections 1, 3, 6, 7): the surface frame and
gravity in it, the wetness map and its stamping, the frame clock and the droplet frame table.

A model (`pipeline/sim/models/<name>.py`) subclasses `ModelSimulation`, sets `state` in its
`__init__` and `retired` (the drops that left) in `step_frame`; the interface the stage uses is
`step_frame() -> work`, `frame_arrays()`, `wetness` and `time` (and, for sim/obstacles.json,
`record_obstacles()` and `obstacles_file()`). The obstacles (`sim.obstacles`, model.md 4.17) are
run from here for every model: `_obstruct` after each substep, `_obstacles_frame_end` after each frame.
"""

from __future__ import annotations

from typing import ClassVar

import numba
import numpy as np

from ..config import Shot
from ..geometry import surface_point
from ..surfaces import surface_kind
from ..texels import texel_centres
from .merging import merge_overlapping, smallest_jxx
from .obstacles import build_obstacles
from .state import DropletState
from .surface import Surface
from .trail import stamp_capsules, trail_shape
from .truetrail import stamp_capsules_true

# OpenMP's threads wake fastest between the short parallel kernels of a frame (measured with the
# paper's model: omp 3.3e7, tbb 3.1e7, workqueue 1.6e7 droplet-substeps/s); numba takes the first
# it finds. Set here, where every model's simulation comes from, before any kernel runs.
numba.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]


def surface_axes(shot: Shot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World directions (X, V, N') of +u, +v and the normal of a plane shot, as arrays (the
    constant frame the plane's kernels run in; a curved kind's frame varies: `chart_field`)."""
    x_axis, v_axis, normal = (a[0] for a in surface_kind(shot.surface).axes(np.full((1, 2), 0.5)))
    return x_axis, v_axis, normal


def local_gravity(shot: Shot) -> tuple[float, float, float]:
    """Gravity (m/s^2) in the plane's frame: along (+u, +v, N')."""
    x_axis, v_axis, normal = surface_axes(shot)
    g = np.asarray(shot.physics.gravity, dtype=np.float64)
    return float(g @ x_axis), float(g @ v_axis), float(g @ normal)


# What became of a drop (the frame table's `fate`, model.md 7): written for each drop in the frame it
# leaves the surface in (alive = False), 0 for the live ones.
FATE_ALIVE = 0
FATE_MERGED = 1  # absorbed by another drop
FATE_OFF_EDGE = 2  # ran off an edge of the chart
FATE_SPENT = 3  # spread into its film
FATE_DETACHED = 4  # let go of the surface (model.md 4.15)
FATE_WIPED = 5  # taken up by an obstacle: a wiper's blade (model.md 4.17)

# Channels of the chart field a curved surface's kernels sample per drop (`sampling.sample_field`).
# The first eight are `sampling.sample_chart`'s; the moving car's air (4.10) rides in two channels of
# its own (`sample_air`: gusts scale the wind, not the car's speed); the metric and the frame's turn
# per chart metre (`SurfaceKind.metric`, `connection`) are `sampling.sample_metric`'s, read off a
# non-developable kind only.
# `on` is 1 where the texel centre lies on the surface, 0 off it (a mesh's uv outside every face);
# where a drop runs off the edge is read from the finer `chart_outline`.
FIELD_CHANNELS = ("g_x", "g_y", "g_n", "wind_x", "wind_y", "k_xx", "k_xy", "k_yy", "air_x", "air_y",
                  "j_xx", "j_xy", "j_yy", "turn_x", "turn_y", "on")


def chart_field(shot: Shot, wind: tuple[float, float, float] = (0.0, 0.0, 0.0),
                air: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """(rows, cols, 16) float64, the maps' texel convention: gravity and wind resolved in the local
    frame (X, V, N), the curvature (k_xx, k_xy, k_yy), the car's air (world m/s, `air`) resolved
    along X and V, the metric (j_xx, j_xy, j_yy) and the frame's turn per chart metre (turn_x,
    turn_y) and whether the texel is on the surface, at each texel (FIELD_CHANNELS, model.md 1); a
    single texel of zeros for a plane, whose kernels keep their constant frame."""
    kind = surface_kind(shot.surface)
    if not kind.curved:
        return np.zeros((1, 1, len(FIELD_CHANNELS)))
    rows, cols = kind.field_shape
    uv = texel_centres(rows, cols)
    x_axis, v_axis, normal = kind.axes(uv)
    g = np.asarray(shot.physics.gravity, dtype=np.float64)
    w = np.asarray(wind, dtype=np.float64)
    car = np.asarray(air, dtype=np.float64)
    field = np.concatenate(
        [np.stack([x_axis @ g, v_axis @ g, normal @ g, x_axis @ w, v_axis @ w], axis=-1), kind.curvature(uv),
         np.stack([x_axis @ car, v_axis @ car], axis=-1), kind.metric(uv), kind.connection(uv),
         kind.on_surface(uv)[:, None].astype(np.float64)], axis=-1
    )
    return np.ascontiguousarray(field.reshape(rows, cols, len(FIELD_CHANNELS)))


def chart_outline(shot: Shot) -> np.ndarray:
    """(rows, cols) uint8 at the kind's `outline_shape`, the maps' texel convention: 1 where the
    texel centre lies on the surface, 0 off it (a mesh's uv outside every face). A drop whose nearest
    texel is off has run off the edge (`sampling.chart_off`). Apart from the chart field so that the
    edge is drawn finely while the field is as coarse as what it samples allows."""
    kind = surface_kind(shot.surface)
    rows, cols = kind.outline_shape
    if (rows, cols) == (1, 1):
        return np.ones((1, 1), dtype=np.uint8)
    on = kind.on_surface(texel_centres(rows, cols))
    return np.ascontiguousarray(on.reshape(rows, cols).astype(np.uint8))


def merge_across_seam(state, width: float, theta: float, density: float, field: np.ndarray | None = None,
                      height: float = 1.0, axis: int = 0) -> None:
    """Merging (4.8) over a wrapping chart's seam, in place: the live drops within two of the
    largest contact radii of u = 0 or u = 1, those near u = 1 moved one chart width back so that
    both sides are neighbours, merged by the same kernel, then put back on the chart (the moved
    ones' trail start moving with them, so their trail stays continuous). `field` and `height` as
    `merge_overlapping`'s: true distances on a chart that is not developable (its seam's reach is
    then in chart metres at the drops' smallest j_xx). `axis` 1: the seam at v = 0 and 1 instead
    (a mesh whose v wraps), its reach at the chart's smallest j_yy."""
    if not state.alive.any():
        return
    coord, stamp, period = ("x", "stamp_x", width) if axis == 0 else ("y", "stamp_y", height)
    pos = getattr(state, coord)
    reach = 2.0 * float(np.max(state.radius[state.alive]))
    if field is not None and axis == 0:
        reach /= max(smallest_jxx(field, state.x, state.y, state.alive, width, height), 1e-6)
    elif field is not None:  # |J (0, dy)| >= j_yy |dy|: the least j_yy on the surface bounds the reach
        on = field[..., FIELD_CHANNELS.index("on")] > 0.5
        reach /= max(float(np.min(field[..., FIELD_CHANNELS.index("j_yy")][on], initial=1.0)), 1e-6)
    near = np.flatnonzero(state.alive & ((pos < reach) | (pos > period - reach)))
    if len(near) < 2:
        return
    shift = np.where(pos[near] > 0.5 * period, period, 0.0)
    sub = {k: getattr(state, k)[near].copy() for k in ("id", "x", "y", "vx", "vy", "mass", "radius", "alive", "parent")}
    sub[coord] -= shift
    if merge_overlapping(sub["id"], sub["x"], sub["y"], sub["vx"], sub["vy"], sub["mass"], sub["radius"],
                         sub["alive"], sub["parent"], theta, density, field, (width, height)) == 0:
        return
    # Only the drops a merge touched change (x - W + W need not give back x's last bit).
    touched = (sub["mass"] != state.mass[near]) | (sub["alive"] != state.alive[near])
    rows = near[touched]
    moved = sub[coord][touched] + shift[touched]
    wrap = np.where(moved >= period, -period, np.where(moved < 0.0, period, 0.0))
    for key in {"x", "y", "vx", "vy", "mass", "radius", "alive", "parent"} - {coord}:
        getattr(state, key)[rows] = sub[key][touched]
    pos[rows] = moved + wrap
    getattr(state, stamp)[rows] += wrap


def merge_across_poles(state, width: float, height: float, theta: float, density: float) -> None:
    """Merging (4.8) over a sphere's poles, in place: the live drops within four of the largest
    contact radii of a pole (true metres along the meridian, where j_yy = 1) are laid out in the
    plane tangent at the pole (polar coordinates: that distance and the longitude 2 pi x / W, their
    velocities resolved there), merged by the same kernel, and the survivors put back on the chart.
    Near a pole the chart's first-order distance reads drops on either side of it up to pi / 2 too
    far apart; in that plane it is true to second order. A survivor carried across the pole starts
    its trail afresh where it is (the trail of a crossing stops at the pole, as a runner's)."""
    if not state.alive.any():
        return
    reach = 4.0 * float(np.max(state.radius[state.alive]))
    keys = ("id", "x", "y", "vx", "vy", "mass", "radius", "alive", "parent")
    for north in (False, True):
        r_all = height - state.y if north else state.y
        near = np.flatnonzero(state.alive & (r_all < reach))
        if len(near) < 2:
            continue
        sub = {k: getattr(state, k)[near].copy() for k in keys}
        r = r_all[near]
        phi = 2.0 * np.pi * sub["x"] / width
        out = np.stack([np.cos(phi), np.sin(phi)], axis=-1)  # away from the pole
        east = np.stack([-np.sin(phi), np.cos(phi)], axis=-1)
        up = -out if north else out  # the chart's +y (north)
        sub["x"], sub["y"] = r * out[:, 0], r * out[:, 1]
        vel = sub["vx"][:, None] * east + sub["vy"][:, None] * up
        sub["vx"], sub["vy"] = vel[:, 0].copy(), vel[:, 1].copy()
        px, py = sub["x"].copy(), sub["y"].copy()
        if merge_overlapping(sub["id"], sub["x"], sub["y"], sub["vx"], sub["vy"], sub["mass"], sub["radius"],
                             sub["alive"], sub["parent"], theta, density) == 0:
            continue
        touched = (sub["mass"] != state.mass[near]) | (sub["alive"] != state.alive[near])
        rows = near[touched]
        for key in ("mass", "radius", "alive", "parent"):
            getattr(state, key)[rows] = sub[key][touched]
        moved = touched & sub["alive"] & ((sub["x"] != px) | (sub["y"] != py))
        rows = near[moved]
        qx, qy = sub["x"][moved], sub["y"][moved]
        rr = np.hypot(qx, qy)
        phi = np.arctan2(qy, qx) % (2.0 * np.pi)
        out = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
        east = np.stack([-np.sin(phi), np.cos(phi)], axis=-1)
        up = -out if north else out
        vel = np.stack([sub["vx"][moved], sub["vy"][moved]], axis=-1)
        x = np.minimum(phi * width / (2.0 * np.pi), np.nextafter(width, 0.0))
        y = height - rr if north else rr
        across = np.abs(x - state.x[rows]) > 0.25 * width
        across &= np.abs(x - state.x[rows]) < 0.75 * width
        state.x[rows], state.y[rows] = x, y
        state.vx[rows], state.vy[rows] = np.sum(vel * east, axis=-1), np.sum(vel * up, axis=-1)
        state.stamp_x[rows[across]], state.stamp_y[rows[across]] = x[across], y[across]


def periodic_images(segments: np.ndarray, counts: np.ndarray, width: float,
                    axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Trail segments and their images one chart width to either side, for a chart whose u wraps:
    a drop's segments stay continuous across the seam (its x runs past the edge before it is
    wrapped) and each image stamps the part that lies on the other side. `axis` 1: images one
    `width` (then the chart's height) up and down, for a chart whose v wraps."""
    left, right = segments.copy(), segments.copy()
    # Slots past a drop's count are unwritten scratch (never stamped): their garbage may be NaN.
    with np.errstate(invalid="ignore", over="ignore"):
        for k in (axis, axis + 2):
            left[:, :, k] -= width
            right[:, :, k] += width
    return np.concatenate([segments, left, right]), np.concatenate([counts, counts, counts])


def seam_images(kind, segments: np.ndarray, counts: np.ndarray, width: float,
                height: float) -> tuple[np.ndarray, np.ndarray]:
    """`periodic_images` across each seam the kind's chart has (u, v or both: a torus's nine)."""
    if kind.wraps_u:
        segments, counts = periodic_images(segments, counts, width)
    if kind.wraps_v:
        segments, counts = periodic_images(segments, counts, height, axis=1)
    return segments, counts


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
        self.kind = surface_kind(shot.surface)
        self.frame = 1
        self.width, self.height = shot.surface.size
        self.wetness = np.zeros(trail_shape(shot.surface.size, shot.trail.resolution), dtype=np.float32)
        self._normals = np.ascontiguousarray(surface.normals)
        self._outline = chart_outline(shot)
        self.retired = None
        self.obstacles = build_obstacles(shot)
        self._blades: list[dict] = [{"name": o.label, "pivot_uv": list(o.table.pivot), "period_s": o.period,
                                     "blade_uv": [], "carried_kg": []} for o in self.obstacles]

    def wettability(self) -> np.ndarray | None:
        """The receding contact angle's field as (cos theta_r - mean) / sd (rows, cols, row 0 = v = 1),
        what a pane's residue settles on (model.md 4.13, 6); None for a model without one."""
        return None

    @property
    def time(self) -> float:
        return (self.frame - 1) / self.shot.shot.fps

    def _stamp(self, segments: np.ndarray, counts: np.ndarray) -> None:
        segments, counts = seam_images(self.kind, segments, counts, self.width, self.height)
        if self.kind.developable:
            stamp_capsules(self.wetness, segments, counts, self.width, self.height, numba.get_num_threads())
        else:  # true widths: the chart field's metric (each model's `_field`, set before it stamps)
            stamp_capsules_true(self.wetness, segments, counts, self.width, self.height, numba.get_num_threads(),
                                self._field)

    def _stamp_spots(self, x: np.ndarray, y: np.ndarray, radius: np.ndarray) -> None:
        """The wet spot under each drop where it appears."""
        spots = np.stack([x, y, x, y, radius], axis=-1)[:, None, :]
        self._stamp(spots, np.ones(len(x), dtype=np.int64))

    def step_frame(self) -> int:
        """Advance to the next frame; returns the number of drop-substeps computed."""
        raise NotImplementedError

    # --- obstacles (model.md 4.17): run between substeps, as merging is ------------------------
    def water_on_obstacles(self) -> float:
        """Water the obstacles carry, kg (in the books beside the drops, the film and what left)."""
        return float(sum(o.carried for o in self.obstacles))

    def _obstruct(self, state: DropletState, k: int) -> None:
        """After substep k of this frame: every obstacle takes up the live drops it met, in place
        (alive False, fate wiped, their water carried)."""
        t0 = self.time + k * self.shot.dt
        for obstacle in self.obstacles:
            taken = obstacle.take(state.x, state.y, state.radius, state.alive, t0, t0 + self.shot.dt)
            if len(taken):
                obstacle.carried += float(np.sum(state.mass[taken]))
                state.alive[taken] = False
                state.fate[taken] = FATE_WIPED

    def _trail_maps(self) -> tuple[np.ndarray, ...]:
        """The maps of the ground wetted that an obstacle clears (the physical model has two)."""
        return (self.wetness,)

    def _obstacles_frame_end(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """At the end of a frame stepped from self.time: the film the obstacles swept away, and the
        (x, y, kg) of the drops they leave (the model adds them, then calls `_obstacles_left`)."""
        t0, t1 = self.time, self.time + 1.0 / self.shot.shot.fps
        s = self.state
        texel = max(self.width / self.wetness.shape[1], self.height / self.wetness.shape[0])
        for obstacle in self.obstacles:
            swept = obstacle.cleared(self.wetness.shape, t0, t1)
            if swept is None:
                continue
            for wet in self._trail_maps():
                wet[swept] = 0.0
            # Drops there now (landed behind the blade) keep the wet spot under them.
            there = s.alive & obstacle.near(s.x, s.y, s.radius + texel, t0, t1)
            if there.any():
                self._stamp_spots(s.x[there], s.y[there], s.radius[there])
        left = [o.leave(t0, t1, self.shot.droplets.contact_angle) for o in self.obstacles]
        owners = [np.full(len(x), i) for i, (x, _, _) in enumerate(left)]
        self._left_by = np.concatenate(owners) if owners else np.zeros(0, np.int64)
        return tuple(np.concatenate([part[j] for part in left]) if left else np.zeros(0) for j in range(3))

    def _obstacles_left(self, ids: np.ndarray, x: np.ndarray, y: np.ndarray, radius: np.ndarray,
                        mass: np.ndarray) -> None:
        """The drops the obstacles left joined with these ids: wet spots under them, booked."""
        if len(ids):
            self._stamp_spots(x, y, radius)
        for obstacle_index, i, m in zip(self._left_by.tolist(), ids.tolist(), mass.tolist()):
            self.obstacles[obstacle_index].released.append([self.frame + 1, i, m])  # the frame it shows in

    def record_obstacles(self) -> None:
        """This frame's state of every obstacle, for sim/obstacles.json (the stage calls it per frame)."""
        for obstacle, entry in zip(self.obstacles, self._blades):
            rec = obstacle.record(self.time)
            entry["blade_uv"].append(rec["blade_uv"])
            entry["carried_kg"].append(rec["carried_kg"])

    def obstacles_file(self) -> dict | None:
        """sim/obstacles.json (model.md 7): per kind, each obstacle's per-frame record; None without any."""
        if not self.obstacles:
            return None
        out: dict[str, list] = {}
        for obstacle, entry in zip(self.obstacles, self._blades):
            out.setdefault(f"{obstacle.name}s", []).append({**entry, "released": obstacle.released})
        return out

    def frame_arrays(self) -> dict[str, np.ndarray]:
        """This frame's droplet table (model.md section 7, `io.simframes.FRAME_COLUMNS`): live drops,
        then those that just left."""
        # Appended, so copied: the table must not change when the state is stepped in place.
        none = self.state.select(np.zeros(len(self.state), dtype=bool))
        rows = self.state.append(self.retired if self.retired is not None else none)
        uv = np.stack([rows.x / self.width, rows.y / self.height], axis=-1)
        x_axis, v_axis, normal = self.kind.axes(uv)
        if not self.kind.curved:  # the plane's one frame, broadcast as before
            x_axis, v_axis, _ = surface_axes(self.shot)
        return {
            "id": rows.id,
            "uv": uv,
            "position": surface_point(self.shot.surface, uv),
            "velocity": rows.vx[:, None] * x_axis + rows.vy[:, None] * v_axis,
            "radius": rows.radius,
            "mass": rows.mass,
            "alive": rows.alive,
            **self.extra_columns(rows, x_axis, v_axis),
            "normal": normal,
            "fate": rows.fate,
        }

    def extra_columns(self, rows: DropletState, x_axis: np.ndarray, v_axis: np.ndarray) -> dict[str, np.ndarray]:
        """The model's own columns of the frame table (`io.simframes.OPTIONAL_FRAME_COLUMNS`)."""
        return {}
