"""`model = "jonsson-hast"`: droplets steered by the bump map's normals (Jonsson & Hast 2002, sec. 3).

Per substep of fixed physical length dt, for every droplet (model.md section 3):
    f_ext = m g;  d = f_ext - (N . f_ext) N  (eq. 2);  a = ((|d| - alpha) / m) d^  (eq. 5)
    v += a dt  (eq. 6);  v_p = projection of v onto the surface plane  (eq. 7);  P += v_p dt  (eq. 8)
    |v_p| <= max_speed, times bumpy_speed_factor where N . N' < 1 - epsilon  (sec. 3.3, eq. 9)

Everything runs in the surface's own frame: x along +u and y along +v (metres, from the
bottom-left corner), z along the polygon normal N'. In that frame the plane projection of
eq. 7 (onto span{T, B}) simply drops z, and gravity is a constant vector. Never imports Mitsuba.

`advance_frame` is the fast path (numba: all substeps of a droplet in registers, droplets in
parallel, capsules stamped afterwards); `reference_substep` is the same physics as plain
vectorised numpy, kept as the readable specification, the test oracle and the benchmark baseline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ...config import Shot
from ...geometry import contact_radius_from_mass
from ..sampling import (
    across_pole,
    bilinear_normal,
    chart_move_between,
    chart_off,
    metric_inverse,
    sample_chart_and_metric,
    sample_normals,
)
from ..simulation import FATE_DETACHED, FATE_OFF_EDGE, ModelSimulation, chart_field, local_gravity
from ..state import DropletState, initial_droplets
from ..surface import Surface
from ..trail import FASTMATH, SEGMENT_FIELDS, close_segments, emit

# --- the physics, one droplet at a time (numba; callable from Python for tests) ----------------


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def substep(
    px: float, py: float, ux: float, uy: float, mass: float, normals: np.ndarray,
    width: float, height: float, gx: float, gy: float, gz: float,
    affinity: float, max_speed: float, bump_epsilon: float, bumpy_factor: float, dt: float,
) -> tuple[float, float, float, float]:
    """One substep of one droplet; returns the new (x, y, vx, vy) in metres and m/s.

    Square roots and divisions bound this loop's speed, so the unit normal is never formed:
    with n the interpolated normal, N = n / |n|, d = f - (n . f) n / (n . n), and the bumpiness
    test N . N' = n_z / |n| < 1 - epsilon is compared squared (n_z > 0 on any height field).
    """
    nx, ny, nz = bilinear_normal(normals, px / width, py / height)
    n2 = nx * nx + ny * ny + nz * nz
    fx, fy, fz = mass * gx, mass * gy, mass * gz
    fn = (fx * nx + fy * ny + fz * nz) / n2
    dx, dy, dz = fx - fn * nx, fy - fn * ny, fz - fn * nz  # eq. 2
    drive = math.sqrt(dx * dx + dy * dy + dz * dz)
    net = drive - affinity  # |d| - alpha: the net push along d^ (eq. 5)
    if net >= 0.0:
        if drive > 0.0:
            k = net * dt / (mass * drive)
            # v + a dt, then eq. 7: the component along N' (here z) is projected away.
            ux += k * dx
            uy += k * dy
    else:
        # Resistance beats the push: decelerate towards rest, never reverse (model.md sec. 3).
        speed = math.sqrt(ux * ux + uy * uy)
        if speed > 0.0:
            slower = max(speed + net / mass * dt, 0.0)
            ux *= slower / speed
            uy *= slower / speed
    smooth = 1.0 - bump_epsilon
    cap = max_speed * bumpy_factor if nz * nz < smooth * smooth * n2 else max_speed
    speed2 = ux * ux + uy * uy
    if speed2 > cap * cap:
        scale = cap / math.sqrt(speed2)
        ux *= scale
        uy *= scale
    return px + ux * dt, py + uy * dt, ux, uy


# Droplets per work item of `advance_frame`: small enough that a chunk's state stays in L1.
CHUNK = 128


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def look_ahead(start: np.ndarray, j: int, field: np.ndarray, x: float, y: float, inv_width: float,
               inv_height: float, metric: bool) -> tuple[float, float, float, float]:
    """At chart (x, y), where a drop's next step starts: its gravity (with `metric` also J^-1 and the
    turn, `chart_move_between`'s) kept in row j of `advance_frame`'s start-of-step values, and
    what the release test reads there, (g_n, k_xx, k_xy, k_yy), all from one set of bilinear weights."""
    g_x, g_y, g_n, _, _, kxx, kxy, kyy, jxx, jxy, jyy, turn_x, turn_y = sample_chart_and_metric(
        field, x * inv_width, y * inv_height, metric)
    start[j, 0], start[j, 1], start[j, 2] = g_x, g_y, g_n
    if metric:
        start[j, 3], start[j, 4], start[j, 5] = metric_inverse(jxx, jxy, jyy)
        start[j, 6], start[j, 7] = turn_x, turn_y
    return g_n, kxx, kxy, kyy


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def write_back(x: np.ndarray, y: np.ndarray, vx: np.ndarray, vy: np.ndarray, alive: np.ndarray, i: int,
               px: float, py: float, ux: float, uy: float) -> None:
    """Drop i's new position and velocity, kept only while it is live (selects, not a branch: a
    retired drop is stepped too, so the physics loops have no early exits)."""
    live = alive[i]
    x[i] = px if live else x[i]
    y[i] = py if live else y[i]
    vx[i] = ux if live else vx[i]
    vy[i] = uy if live else vy[i]


@numba.njit(cache=True, parallel=True, error_model="numpy", fastmath=FASTMATH)
def advance_frame(
    x: np.ndarray, y: np.ndarray, vx: np.ndarray, vy: np.ndarray, radius: np.ndarray,
    mass: np.ndarray, alive: np.ndarray, stamp_x: np.ndarray, stamp_y: np.ndarray,
    normals: np.ndarray, width: float, height: float, gx: float, gy: float, gz: float,
    affinity: float, max_speed: float, bump_epsilon: float, bumpy_factor: float, dt: float,
    substeps: int, segments: np.ndarray, segment_count: np.ndarray,
    field: np.ndarray, outline: np.ndarray, curved: bool, wrap_u: bool, fate: np.ndarray, metric: bool = False,
    poles: bool = False, wrap_v: bool = False,
) -> None:
    """Advance every live droplet by `substeps` substeps, in place.

    Within a chunk the substep loop is outside the droplet loop and the physics loop has no
    early exits: one droplet's substeps form a dependency chain of square roots and divisions,
    and interleaving independent droplets lets the CPU overlap them.

    The trail is collected, not stamped, here: a droplet emits a capsule segment from where it
    was last stamped whenever it has moved its contact radius a (a capsule covers a straight
    path exactly; over a chord of length a the path's curvature is far below a texel) and when it
    leaves the surface; `trail.close_segments` adds the end-of-frame one. segments:
    (n, capacity, 5) output rows (x0, y0, x1, y1, a); segment_count: (n,) output.

    On a curved surface (`curved`) gravity is read per droplet from the chart field
    (`simulation.chart_field`) and a droplet lets go when m (kappa v^2 + g . n) exceeds the
    affinity alpha (model.md 4.15: the paper's resistance taken as its adhesion too); with
    `wrap_u` (`wrap_v`) a droplet crossing u (v) = 0 / 1 goes on from the other side. fate (n,): set on leaving.
    With `metric` (a kind that is not developable) the velocity is in m/s in the local orthonormal
    frame, the droplet moves J^-1 v dt in the chart and its velocity is carried into the new frame
    (`sampling.chart_move_between`); with `poles` one crossing a pole comes out at u + 1/2, heading back.
    """
    n = x.shape[0]
    capacity = segments.shape[1]
    # The chart lookups scale by reciprocals (divisions there were 5 % of the metric path's time).
    inv_w = 1.0 / width
    inv_h = 1.0 / height
    for chunk in numba.prange((n + CHUNK - 1) // CHUNK):
        lo = chunk * CHUNK
        hi = min(n, lo + CHUNK)
        # On a curved chart, each drop's gravity and metric where it is (columns g_x, g_y, g_n, J^-1's i_xx,
        # i_xy, i_yy and the turn): looked up once where a step ends, with the curvature its release test
        # reads (kept in columns 8-11 where the move looks it up), and kept for the next step, which starts
        # there. A row per drop, so a lookup writes one drop's values side by side (7 % faster than a row
        # per value on the metric path, docs/benchmarks.md).
        start = np.empty((hi - lo, 12)) if curved else np.empty((0, 12))
        velocity = np.empty((hi - lo, 2)) if metric else np.empty((0, 2))  # a substep's, before its move
        for i in range(lo, hi):
            segment_count[i] = 0
            if curved:
                look_ahead(start, i - lo, field, x[i], y[i], inv_w, inv_h, metric)
        for _ in range(substeps):
            # Physics first, in a loop with no early exits, so independent droplets overlap;
            # a retired droplet is stepped too but never written back.
            for i in range(lo, hi):
                gxi, gyi, gzi = gx, gy, gz
                if curved:
                    gxi, gyi, gzi = start[i - lo, 0], start[i - lo, 1], start[i - lo, 2]
                px, py, ux, uy = substep(
                    x[i], y[i], vx[i], vy[i], mass[i], normals, width, height, gxi, gyi, gzi,
                    affinity, max_speed, bump_epsilon, bumpy_factor, dt,
                )
                if metric:  # moved in the chart by the loop below
                    velocity[i - lo, 0], velocity[i - lo, 1] = ux, uy
                    continue
                write_back(x, y, vx, vy, alive, i, px, py, ux, uy)
            if metric:
                # The step is true metres in the frame: J^-1 in the chart, the velocity carried along, by
                # the trapezoid rule between the start and the end the start predicts, where the next
                # step's values are looked up. A loop of its own: short, so the CPU overlaps one drop's
                # lookup with the next's.
                for i in range(lo, hi):
                    j = i - lo
                    dx, dy = velocity[j, 0] * dt, velocity[j, 1] * dt
                    cx0 = start[j, 3] * dx + start[j, 4] * dy
                    cy0 = start[j, 5] * dy
                    turn_x0, turn_y0 = start[j, 6], start[j, 7]
                    start[j, 8], start[j, 9], start[j, 10], start[j, 11] = look_ahead(
                        start, j, field, x[i] + cx0, y[i] + cy0, inv_w, inv_h, metric)
                    px, py, c, s = chart_move_between(x[i], y[i], dx, dy, cx0, cy0, turn_x0, turn_y0, start[j, 3],
                                                      start[j, 4], start[j, 5], start[j, 6], start[j, 7])
                    ux, uy = velocity[j, 0], velocity[j, 1]
                    write_back(x, y, vx, vy, alive, i, px, py, ux * c + uy * s, uy * c - ux * s)
            for i in range(lo, hi):
                if not alive[i]:
                    continue
                px, py = x[i], y[i]
                crossed = False
                if poles:
                    qx, qy, crossed = across_pole(px, py, width, height)
                    if crossed:  # its trail runs to the pole; it goes on from the other side, heading away
                        count = segment_count[i]
                        if count < capacity - 1:
                            emit(segments, i, count, stamp_x[i], stamp_y[i], px, py, radius[i])
                            segment_count[i] = count + 1
                        px, py = qx, qy
                        x[i], y[i] = px, py
                        vx[i], vy[i] = -vx[i], -vy[i]
                        stamp_x[i], stamp_y[i] = px, py
                off = (not wrap_v and (py < 0.0 or py > height)) or (not wrap_u and (px < 0.0 or px > width))
                detached = False
                if curved and not off:
                    if metric and not crossed:  # the move looked them up
                        g_n, kxx, kxy, kyy = start[i - lo, 8], start[i - lo, 9], start[i - lo, 10], start[i - lo, 11]
                    else:
                        g_n, kxx, kxy, kyy = look_ahead(start, i - lo, field, px, py, inv_w, inv_h, metric)
                    off = chart_off(outline, px * inv_w, py * inv_h)  # off a mesh's faces
                    ux, uy = vx[i], vy[i]
                    pull = mass[i] * (kxx * ux * ux + 2.0 * kxy * ux * uy + kyy * uy * uy + g_n)
                    detached = not off and pull > affinity
                elif gz > 0.0 and not off:  # an overhanging plane: its weight pulls it off
                    detached = mass[i] * gz > affinity
                gone = off or detached
                lx, ly, a = stamp_x[i], stamp_y[i], radius[i]
                count = segment_count[i]
                # The last slot is kept for the end-of-frame segment.
                if gone or ((px - lx) ** 2 + (py - ly) ** 2 >= a * a and count < capacity - 1):
                    emit(segments, i, count, lx, ly, px, py, a)
                    segment_count[i] = count + 1
                    stamp_x[i], stamp_y[i] = px, py
                if gone:
                    alive[i] = False
                    fate[i] = FATE_DETACHED if detached else FATE_OFF_EDGE
                elif wrap_u and (px < 0.0 or px >= width):
                    shift = width if px < 0.0 else -width
                    if poles:  # near a pole a step can go round more than once
                        shift = -width * math.floor(px / width)
                    x[i] = px + shift
                    stamp_x[i] += shift
                    if curved:  # x + W need not give back the lookup at x to the last bit
                        look_ahead(start, i - lo, field, x[i], y[i], inv_w, inv_h, metric)
                if not gone and wrap_v and (py < 0.0 or py >= height):  # across a seam along u, likewise
                    shift = height if py < 0.0 else -height
                    y[i] = py + shift
                    stamp_y[i] += shift
                    if curved:
                        look_ahead(start, i - lo, field, x[i], y[i], inv_w, inv_h, metric)


# --- the same physics in plain numpy (specification, oracle, baseline) -------------------------


def gram_schmidt_direction(force: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """d = f - (N . f) N for arrays (..., 3) (eq. 2)."""
    return force - np.sum(normal * force, axis=-1, keepdims=True) * normal


def reference_substep(state: DropletState, dyn: Dynamics, normals: np.ndarray) -> None:
    """One substep of all live droplets in plain numpy, in place (no trail)."""
    live = state.alive
    p = np.stack([state.x[live], state.y[live]], axis=-1)
    vel = np.stack([state.vx[live], state.vy[live]], axis=-1)
    m = state.mass[live][:, None]
    n = sample_normals(normals, p[:, 0] / dyn.width, p[:, 1] / dyn.height)
    d = gram_schmidt_direction(m * np.asarray(dyn.gravity_local), n)
    drive = np.linalg.norm(d, axis=-1, keepdims=True)
    net = drive - dyn.affinity
    d_hat = np.divide(d, drive, out=np.zeros_like(d), where=drive > 0)
    pushed = vel + np.maximum(net, 0.0) / m * dyn.dt * d_hat[:, :2]
    speed = np.linalg.norm(vel, axis=-1, keepdims=True)
    slower = np.maximum(speed + net / m * dyn.dt, 0.0)
    braked = vel * np.divide(slower, speed, out=np.zeros_like(speed), where=speed > 0)
    vel = np.where(net >= 0, pushed, braked)
    cap = np.where(n[:, 2:] < 1.0 - dyn.bump_epsilon, dyn.max_speed * dyn.bumpy_speed_factor, dyn.max_speed)
    speed = np.linalg.norm(vel, axis=-1, keepdims=True)
    vel = vel * np.minimum(1.0, np.divide(cap, speed, out=np.ones_like(speed), where=speed > 0))
    p = p + vel * dyn.dt
    state.x[live], state.y[live] = p[:, 0], p[:, 1]
    state.vx[live], state.vy[live] = vel[:, 0], vel[:, 1]
    off = (p[:, 0] < 0) | (p[:, 0] > dyn.width) | (p[:, 1] < 0) | (p[:, 1] > dyn.height)
    state.alive[np.flatnonzero(live)[off]] = False


# --- state ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Dynamics:
    """The shot's physics constants in the surface frame (SI units)."""

    width: float
    height: float
    gravity_local: tuple[float, float, float]
    """Gravity (m/s^2) along (+u, +v, N')."""
    affinity: float
    max_speed: float
    bump_epsilon: float
    bumpy_speed_factor: float
    dt: float

    @staticmethod
    def from_shot(shot: Shot) -> Dynamics:
        return Dynamics(
            width=shot.surface.size[0],
            height=shot.surface.size[1],
            gravity_local=local_gravity(shot),
            affinity=shot.physics.affinity,
            max_speed=shot.physics.max_speed,
            bump_epsilon=shot.physics.bump_epsilon,
            bumpy_speed_factor=shot.physics.bumpy_speed_factor,
            dt=shot.dt,
        )


class Simulation(ModelSimulation):
    """A shot's droplets and trail under the paper's model, advanced one frame at a time."""

    model = "jonsson-hast"

    def __init__(self, shot: Shot, surface: Surface):
        super().__init__(shot, surface)
        self.dynamics = Dynamics.from_shot(shot)
        self._field = chart_field(shot)
        self.state = initial_droplets(shot, np.random.default_rng(shot.shot.seed))
        # A droplet moves at most max_speed / fps per frame, so this many spacing-triggered
        # segments (plus the end-of-frame one) always fit.
        travel = shot.physics.max_speed / shot.shot.fps
        spacing = shot.droplets.radius[0]
        self._capacity = int(min(shot.shot.substeps, math.ceil(travel / spacing))) + 2
        self._segments = np.empty((len(self.state), self._capacity, SEGMENT_FIELDS))
        self._counts = np.zeros(len(self.state), dtype=np.int64)
        self._next_id = len(self.state)  # drops an obstacle leaves take the next ids
        s = self.state
        self._stamp_spots(s.x, s.y, s.radius)

    def step_frame(self) -> int:
        """Advance to the next frame; returns the number of droplet-substeps computed."""
        s, dyn = self.state, self.dynamics
        n = len(s)
        work = n * self.shot.shot.substeps  # the state holds live droplets only
        if self._segments.shape[0] < n:
            self._segments = np.empty((n, self._capacity, SEGMENT_FIELDS))
            self._counts = np.zeros(n, dtype=np.int64)
        segments = self._segments[:n]
        counts = self._counts[:n]  # advance_frame zeroes what it uses
        # With obstacles the substeps run one call each, the obstacles between them (model.md 4.17).
        calls = self.shot.shot.substeps if self.obstacles else 1
        for k in range(calls):
            advance_frame(
                s.x, s.y, s.vx, s.vy, s.radius, s.mass, s.alive, s.stamp_x, s.stamp_y, self._normals,
                dyn.width, dyn.height, *dyn.gravity_local, dyn.affinity, dyn.max_speed,
                dyn.bump_epsilon, dyn.bumpy_speed_factor, dyn.dt, self.shot.shot.substeps // calls, segments,
                counts, self._field, self._outline, self.kind.curved, self.kind.wraps_u, s.fate,
                not self.kind.developable,
                self.kind.poles, self.kind.wraps_v,
            )
            if self.obstacles:
                self._stamp(segments, counts)
                counts[:] = 0
                self._obstruct(s, k)
        close_segments(s.x, s.y, s.radius, s.alive, s.stamp_x, s.stamp_y, segments, counts)
        self._stamp(segments, counts)
        # Droplets that left this frame are reported once (alive = False), then dropped.
        if s.alive.all():
            self.retired = None
        else:
            self.retired = s.select(~s.alive)
            self.state = s.select(s.alive)
        if self.obstacles:
            self._leave_obstacles_water()
        self.frame += 1
        return work

    def _leave_obstacles_water(self) -> None:
        """The film the obstacles swept away, and the drops they leave: new ids, at rest (4.17)."""
        x, y, mass = self._obstacles_frame_end()
        if not len(x):
            return
        k = len(x)
        ids = np.arange(self._next_id, self._next_id + k, dtype=np.int64)
        self._next_id += k
        radius = contact_radius_from_mass(mass, self.shot.droplets.contact_angle)
        zeros = np.zeros(k)
        self.state = self.state.append(DropletState(
            id=ids, x=x, y=y, vx=zeros.copy(), vy=zeros.copy(), radius=radius, mass=mass, alive=np.ones(k, bool),
            stamp_x=x.copy(), stamp_y=y.copy(), fate=np.zeros(k, np.int8),
        ))
        self._obstacles_left(ids, x, y, radius, mass)


SIMULATION = Simulation
