"""`model = "physical"`: sliding drops as real physics has them (model.md section 4).

The bump normal still steers (the paper's Gram-Schmidt direction, eq. 2), but resistance is the
friction of a sliding drop, F(U) = F0 + beta w eta U against the velocity (Li et al. 2023), held
static by the Furmidge retention F0 = k gamma w (cos theta_r - cos theta_a) (4.3, 4.4). Per substep:

    F   = tangent part of d (eq. 2, gravity + wind) + channelling + trail attraction
    static: if |v + F dt / m| <= F0 dt / m the drop stays (or comes to) rest
    else:   m dv/dt = F - F0 d^ - beta w eta v, integrated exactly over the substep with F taken
            at the predicted midpoint (exponential integrator: exact terminal speed, 2nd order)

then the drop leaves a film and shrinks (4.5), sheds pearls above the critical capillary number
(4.6) and lengthens along its heading (5). Merging, rain and drying run between substeps and
frames (`dynamics.Simulation`). Every drop is independent within a substep, so the kernel is
deterministic at any thread count. Surface-local frame as in `dynamics`: x along +u, y along +v.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .fields import footprint_bumpiness, sample_scalar
from .pinning import MAX_SAMPLES, MIN_SAMPLES, contact_line_force
from .sampling import sample_normal
from .trail import FASTMATH

# Indices into the parameter vector handed to the kernel (one float64 array keeps the numba
# signature short; `PhysicalParams.vector` builds it).
(
    P_WIDTH, P_HEIGHT, P_GX, P_GY, P_GZ, P_DT, P_GAMMA, P_ETA, P_BETA, P_RETENTION, P_WET_RETENTION,
    P_FILM, P_CA_PEARL, P_PEARL_FRACTION, P_PEARL_SPACING, P_ATTRACT, P_CHANNEL, P_WX, P_WY,
    P_GUST, P_GUST_OMEGA, P_GUST_PHASE, P_DRAG, P_HCAP, P_MASS_PER_A3, P_EMAX, P_A_MIN,
    P_PINNING, P_WETTING, P_PEARLS, P_FOOTPRINT, P_AFFINITY_BUMP,
    P_HETERO, P_RETENTION_K, P_PIN_LENGTH, P_COSR_MEAN, P_COSR_SD,
) = range(37)
N_PARAMS = 37
# Heterogeneous pearling (4.14): a cornered tail pinches off where its receding line crosses a defect
# that pins it this many standard deviations beyond the mean (cos theta_r above), and not again within
# its own contact radius; the pearl's size scales with the defect's strength within these bounds.
PEARL_DEFECT = 1.0
PEARL_SIZE_BOUNDS = (0.5, 2.0)
AIR_DENSITY = 1.2  # kg / m^3
# Rim samples for the trail attraction (a contact line split into this many arcs).
RIM_SAMPLES = 8
# A drop whose contact radius has shrunk below this has spread into its film: it is spent.
SPENT_RADIUS = 2e-5
# A drop whose terminal speed falls below this has stopped (a contact line does not creep
# smoothly to rest: it sticks); without it a shrinking drop would crawl on for ever at U -> 0.
STOP_SPEED = 3e-3  # m/s
# Elongation (footprint length over width) at and above the pearling capillary number; Podgorski
# et al. (PRL 2001) show drops about twice as long as wide when their corner starts to shed.
ELONGATION_MAX = 2.0


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _attraction(wetness, px, py, ux, uy, a, p) -> tuple[float, float]:
    """Wet ground under part of the contact line pulls it that way (4.7): the sum over the rim of
    wetness times the outward direction, each arc weighing gamma dcos ds. Only the part across
    the velocity: a sliding drop's own wet track behind it does not hold it back."""
    width = p[P_WIDTH]
    height = p[P_HEIGHT]
    ax = 0.0
    ay = 0.0
    for k in range(RIM_SAMPLES):
        phi = 2.0 * math.pi * k / RIM_SAMPLES
        cx = math.cos(phi)
        cy = math.sin(phi)
        wk = sample_scalar(wetness, (px + a * cx) / width, (py + a * cy) / height)
        ax += wk * cx
        ay += wk * cy
    arc = p[P_GAMMA] * p[P_ATTRACT] * 2.0 * math.pi * a / RIM_SAMPLES
    ax *= arc
    ay *= arc
    speed2 = ux * ux + uy * uy
    if speed2 > 0.0:
        along = (ax * ux + ay * uy) / speed2
        ax -= along * ux
        ay -= along * uy
    return ax, ay


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _wet_ahead(wetness, px, py, hx, hy, reach, p) -> float:
    """Mean wetness on the arc just ahead of the advancing contact line (heading and +-45 deg),
    beyond the drop's own wet spot: wet ground ahead is easier to advance on (4.7)."""
    width = p[P_WIDTH]
    height = p[P_HEIGHT]
    total = 0.0
    for k in range(3):
        c = math.cos((k - 1) * 0.25 * math.pi)
        sn = math.sin((k - 1) * 0.25 * math.pi)
        dx = hx * c - hy * sn
        dy = hx * sn + hy * c
        total += min(1.0, sample_scalar(wetness, (px + reach * dx) / width, (py + reach * dy) / height))
    return total / 3.0


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _advance(px, py, ux, uy, m, a, dt, normals, p, wind2, wind_x, wind_y, extra_x, extra_y, retention):
    """One piece of a substep: (x, y, vx, vy) after dt seconds of the module header's equations."""
    width = p[P_WIDTH]
    height = p[P_HEIGHT]
    gamma = p[P_GAMMA]
    w = 2.0 * a
    # The bump force is taken at the piece's predicted midpoint: second order in dt.
    um = (px + 0.5 * dt * ux) / width
    vm = (py + 0.5 * dt * uy) / height
    # Driving force: gravity (and wind) made tangent to the bump (eq. 2), then kept on the plane.
    fx = m * p[P_GX] + p[P_DRAG] * (w * a * p[P_HCAP]) * wind2 * wind_x
    fy = m * p[P_GY] + p[P_DRAG] * (w * a * p[P_HCAP]) * wind2 * wind_y
    fz = m * p[P_GZ]
    nx, ny, nz = sample_normal(normals, um, vm)
    fn = fx * nx + fy * ny + fz * nz
    drive_x = fx - fn * nx
    drive_y = fy - fn * ny
    if p[P_CHANNEL] > 0.0:  # -k gamma a grad(h), grad(h) = -(n_x, n_y) / n_z (4.12)
        drive_x += p[P_CHANNEL] * gamma * a * nx / nz
        drive_y += p[P_CHANNEL] * gamma * a * ny / nz
    drive_x += extra_x
    drive_y += extra_y
    # Velocity: static retention holds a drop the push cannot free (Coulomb: it stops, never
    # reverses); otherwise m dv/dt = F - F0 d^ - c v is integrated exactly over the piece
    # for the force held at its midpoint value (an exponential integrator: exact terminal
    # speed and no step limit from the viscous time m / c).
    tx = ux + drive_x * dt / m
    ty = uy + drive_y * dt / m
    trial = math.sqrt(tx * tx + ty * ty)
    if trial <= retention * dt / m:
        tx = 0.0
        ty = 0.0
        qx = px
        qy = py
    else:
        c = p[P_BETA] * w * p[P_ETA]
        rate = c / m
        decay = math.exp(-rate * dt)
        sx = (drive_x - retention * tx / trial) / c  # the terminal velocity of this force
        sy = (drive_y - retention * ty / trial) / c
        nvx = sx + (ux - sx) * decay
        nvy = sy + (uy - sy) * decay
        creep = math.sqrt(sx * sx + sy * sy) < STOP_SPEED and nvx * nvx + nvy * nvy < STOP_SPEED**2
        if creep or nvx * tx + nvy * ty < 0.0:  # friction carries it through rest, or to a crawl: it stops
            tx = 0.0
            ty = 0.0
            qx = px + 0.5 * dt * ux
            qy = py + 0.5 * dt * uy
        else:
            ramp = (1.0 - decay) / rate
            qx = px + sx * dt + (ux - sx) * ramp
            qy = py + sy * dt + (uy - sy) * ramp
            tx = nvx
            ty = nvy
    return qx, qy, tx, ty


@numba.njit(cache=True, parallel=True, error_model="numpy", fastmath=FASTMATH)
def physical_step(
    x, y, vx, vy, mass, radius, alive, hx, hy, elongation, pearl_run, stamp_x, stamp_y,
    segments, segment_count, pearls, pearl_count, film, normals, wetness, affinity, cos_a, cos_r, p, t,
) -> None:
    """One substep of every live drop, in place (see the module header for the equations).

    segments (n, capacity, 5) and segment_count (n,): trail capsules as in `dynamics.advance_frame`;
    pearls (n, capacity, 3) rows (x, y, mass) and pearl_count (n,): pearls shed this frame;
    film (n,): mass each drop left behind this frame (kg); wetness, affinity: (rows, cols) maps;
    cos_a, cos_r: the pinning field (4.13, used when P_HETERO); p: the parameter vector (P_*);
    t: the time at the start of the substep, seconds.
    """
    n = x.shape[0]
    width = p[P_WIDTH]
    height = p[P_HEIGHT]
    dt = p[P_DT]
    gamma = p[P_GAMMA]
    seg_capacity = segments.shape[1]
    pearl_capacity = pearls.shape[1]
    gust = 1.0 + p[P_GUST] * math.sin(p[P_GUST_OMEGA] * t + p[P_GUST_PHASE])
    wind_x = p[P_WX] * gust
    wind_y = p[P_WY] * gust
    wind2 = math.sqrt(wind_x * wind_x + wind_y * wind_y)
    # Beyond this distance from a stamped disc's contact line the trail map reads dry.
    texel = max(width / wetness.shape[1], height / wetness.shape[0])
    bump_texel = min(width / normals.shape[1], height / normals.shape[0])
    for i in numba.prange(n):
        if not alive[i]:
            continue
        a = radius[i]
        m = mass[i]
        px = x[i]
        py = y[i]
        ux = vx[i]
        uy = vy[i]
        u = px / width
        v = py / height
        w = 2.0 * a  # contact width
        retention = 0.0
        factor = 1.0
        if p[P_PINNING] > 0.0:
            factor = sample_scalar(affinity, u, v)
            if p[P_FOOTPRINT] > 0.0 and p[P_AFFINITY_BUMP] > 0.0:
                bump = footprint_bumpiness(normals, u, v, a / width, a / height, int(p[P_FOOTPRINT]))
                factor *= 1.0 + p[P_AFFINITY_BUMP] * bump
            retention = p[P_RETENTION] * gamma * w * factor
        hetero = p[P_PINNING] > 0.0 and p[P_HETERO] > 0.0
        samples = MIN_SAMPLES
        if hetero:  # contact-line samples at most half a correlation length apart (pinning.line_samples)
            samples = int(math.ceil(2.0 * math.pi * a / (0.5 * p[P_PIN_LENGTH])))
            samples = min(MAX_SAMPLES, max(MIN_SAMPLES, samples + samples % 2))
        g_in_plane = math.sqrt(p[P_GX] ** 2 + p[P_GY] ** 2)
        tail_z = 0.0
        # The bump map's force varies texel by texel: a substep is cut into pieces that each move
        # the drop at most one bump texel, so the result converges with the map, not with dt
        # (at 10 substeps a fast drop crosses several texels per substep).
        reach_v = math.sqrt(ux * ux + uy * uy) + 2.0 * math.sqrt(p[P_GX] ** 2 + p[P_GY] ** 2 + p[P_GZ] ** 2) * dt
        pieces = min(64, max(1, int(math.ceil(reach_v * dt / min(bump_texel, texel)))))
        heading_x = hx[i]
        heading_y = hy[i]
        h = dt / pieces
        qx = px
        qy = py
        tx = ux
        ty = uy
        for _ in range(pieces):
            moving = math.sqrt(tx * tx + ty * ty)
            if moving > 0.0:
                heading_x = tx / moving
                heading_y = ty / moving
            pull_x = 0.0
            pull_y = 0.0
            if p[P_ATTRACT] > 0.0:
                pull_x, pull_y = _attraction(wetness, qx, qy, tx, ty, a, p)
            held = retention
            if hetero:
                # Furmidge over the contact line (4.13): moving, along the velocity; at rest, along
                # the fall line (where it would go). Moving, the line's sideways pull steers it.
                if moving > 0.0:
                    ex = tx / moving
                    ey = ty / moving
                elif g_in_plane > 0.0:
                    ex = p[P_GX] / g_in_plane
                    ey = p[P_GY] / g_in_plane
                else:
                    ex = heading_x
                    ey = heading_y
                eff, side = contact_line_force(cos_a, cos_r, qx, qy, a, ex, ey, width, height, samples)
                scale = p[P_RETENTION_K] * gamma * w * factor
                held = scale * max(eff, 0.0)
                if moving > 0.0:
                    pull_x -= scale * side * ey
                    pull_y += scale * side * ex
                    # The tail's receding line: how strongly the ground right behind it pins (4.14).
                    cr = sample_scalar(cos_r, (qx - a * ex) / width, (qy - a * ey) / height)
                    tail_z = max(tail_z, (cr - p[P_COSR_MEAN]) / p[P_COSR_SD])
            if held > 0.0 and p[P_WET_RETENTION] > 0.0:
                held *= 1.0 - p[P_WET_RETENTION] * _wet_ahead(wetness, qx, qy, heading_x, heading_y, a + 1.5 * texel, p)
            qx, qy, tx, ty = _advance(
                qx, qy, tx, ty, m, a, h, normals, p, wind2, wind_x, wind_y, pull_x, pull_y, held
            )
        vx[i] = tx
        vy[i] = ty
        x[i] = qx
        y[i] = qy
        step = math.sqrt((qx - px) ** 2 + (qy - py) ** 2)
        new_speed = math.sqrt(tx * tx + ty * ty)
        if new_speed > 0.0:
            hx[i] = tx / new_speed
            hy[i] = ty / new_speed
        capillary = p[P_ETA] * new_speed / gamma
        elongation[i] = 1.0 + (ELONGATION_MAX - 1.0) * min(1.0, capillary / p[P_CA_PEARL])
        # Wetting: the film left over the path (4.5).
        if p[P_WETTING] > 0.0 and step > 0.0:
            lost = min(m, p[P_FILM] * w * step)
            m -= lost
            film[i] += lost
        # Pearls from the tail above the critical capillary number (4.6).
        if p[P_PEARLS] > 0.0 and capillary > p[P_CA_PEARL]:
            pearl_run[i] += step
            if hetero:  # pinch-off where the cornered tail crosses a defect, at most once per radius
                pinch = tail_z >= PEARL_DEFECT and pearl_run[i] >= a
                size = min(PEARL_SIZE_BOUNDS[1], max(PEARL_SIZE_BOUNDS[0], tail_z / PEARL_DEFECT))
            else:
                pinch = pearl_run[i] >= p[P_PEARL_SPACING] * a
                size = 1.0
            if pinch and pearl_count[i] < pearl_capacity:
                shed = p[P_PEARL_FRACTION] * size * m
                k = pearl_count[i]
                # Left just behind the tail, clear of the drop's contact line (so it does not
                # merge straight back): centre distance a + its own radius, and a hair more.
                behind = 1.02 * (a + (shed / p[P_MASS_PER_A3]) ** (1.0 / 3.0))
                pearls[i, k, 0] = qx - hx[i] * behind
                pearls[i, k, 1] = qy - hy[i] * behind
                pearls[i, k, 2] = shed
                pearl_count[i] = k + 1
                m -= shed
                pearl_run[i] = 0.0
        else:
            pearl_run[i] = 0.0
        mass[i] = m
        a = (m / p[P_MASS_PER_A3]) ** (1.0 / 3.0) if m > 0.0 else 0.0
        radius[i] = a
        off = qx < 0.0 or qx > width or qy < 0.0 or qy > height
        spent = a < p[P_A_MIN]
        if spent:  # spread into its film
            film[i] += m
            mass[i] = 0.0
        # Trail capsules, as in the paper model: whenever the drop has moved its contact radius.
        lx = stamp_x[i]
        ly = stamp_y[i]
        count = segment_count[i]
        reach = max(a, p[P_A_MIN])
        if off or spent or ((qx - lx) ** 2 + (qy - ly) ** 2 >= reach * reach and count < seg_capacity - 1):
            segments[i, count, 0] = lx
            segments[i, count, 1] = ly
            segments[i, count, 2] = qx
            segments[i, count, 3] = qy
            segments[i, count, 4] = reach
            segment_count[i] = count + 1
            stamp_x[i] = qx
            stamp_y[i] = qy
        if off or spent:
            alive[i] = False


def close_segments(x, y, radius, alive, stamp_x, stamp_y, segments, segment_count) -> None:
    """The end-of-frame capsule of every live drop that moved since its last one."""
    moved = np.flatnonzero(alive & ((x != stamp_x) | (y != stamp_y)) & (segment_count < segments.shape[1]))
    segments[moved, segment_count[moved]] = np.stack(
        [stamp_x[moved], stamp_y[moved], x[moved], y[moved], radius[moved]], axis=-1
    )
    segment_count[moved] += 1
    stamp_x[moved], stamp_y[moved] = x[moved], y[moved]


# --- the simulation of a shot under this model ---------------------------------------------------


class PhysicalSimulation:
    """A shot's drops, trail and water budget under `model = "physical"`, a frame at a time.

    Same interface as `dynamics.Simulation` (step_frame, frame_arrays, wetness, time). Between
    substeps overlapping drops merge (4.8); between frames pearls and rain join as new drops with
    new ids (4.6, 4.9) and the trail dries (4.11). `water_left` (kg) is the film left behind,
    `water_gone` (kg) what ran off the surface: drops + water_left + water_gone = water_in.
    """

    def __init__(self, shot, surface):
        from ..geometry import cap_volume, droplet_mass, surface_frame
        from .dynamics import initial_droplets
        from .trail import trail_shape

        self.shot = shot
        phys = shot.physics
        self.frame = 1
        self.width, self.height = shot.surface.size
        self._normals = np.ascontiguousarray(surface.normals)
        self.wetness = np.zeros(trail_shape(shot.surface.size, shot.trail.resolution), dtype=np.float32)
        rng = np.random.default_rng(shot.shot.seed)
        s = initial_droplets(shot, rng)
        self._theta = shot.droplets.contact_angle
        self.state = s
        n = len(s.id)
        self.parent = np.full(n, -1, np.int64)
        self.elongation = np.ones(n)
        x_axis, v_axis, normal = (np.asarray(a) for a in surface_frame(shot.surface.tilt))
        g = np.asarray(phys.gravity, dtype=np.float64)
        down = np.array([g @ x_axis, g @ v_axis])
        down = down / np.linalg.norm(down) if np.linalg.norm(down) > 0 else np.array([0.0, -1.0])
        self._down = down
        self.hx = np.full(n, down[0])
        self.hy = np.full(n, down[1])
        self.pearl_run = np.zeros(n)
        self._axes = (x_axis, v_axis)
        self._rain_rng = np.random.default_rng([shot.shot.seed, 4_9])  # rain: a stream of its own
        self.next_id = n
        if shot.rain.beads:  # static beads, scattered over the whole surface
            lo, hi = shot.rain.bead_radius
            bx = rng.uniform(0.0, self.width, shot.rain.beads)
            by = rng.uniform(0.0, self.height, shot.rain.beads)
            radius = rng.uniform(lo, hi, shot.rain.beads)
            self._add(bx, by, droplet_mass(radius, self._theta), np.full(len(bx), -1, np.int64))
        if phys.merging:  # beads scattered onto each other or onto a drop are one drop from the start
            from .merging import merge_overlapping

            s = self.state
            merge_overlapping(s.id, s.x, s.y, s.vx, s.vy, s.mass, s.radius, s.alive, self.parent, self._theta, 1000.0)
            keep = s.alive.copy()
            self.state = s.select(keep)
            self.parent, self.elongation = np.full(int(keep.sum()), -1, np.int64), self.elongation[keep]
            self.hx, self.hy, self.pearl_run = self.hx[keep], self.hy[keep], self.pearl_run[keep]
        s = self.state
        n = len(s.id)
        self.water_in = float(np.sum(s.mass))
        self.water_left = 0.0
        self.water_gone = 0.0
        self._retired: dict[str, np.ndarray] | None = None
        theta_a, theta_r = phys.angles()
        theta = math.radians(self._theta)
        wind = np.asarray(phys.wind, dtype=np.float64)
        params = np.zeros(N_PARAMS)
        params[[P_WIDTH, P_HEIGHT]] = self.width, self.height
        params[[P_GX, P_GY, P_GZ]] = g @ x_axis, g @ v_axis, g @ normal
        params[P_DT] = shot.dt
        params[P_GAMMA] = phys.surface_tension
        params[P_ETA] = phys.viscosity
        params[P_BETA] = phys.resolved("friction_beta")
        params[P_RETENTION] = phys.retention_k * (math.cos(math.radians(theta_r)) - math.cos(math.radians(theta_a)))
        params[P_WET_RETENTION] = phys.wet_retention
        params[P_FILM] = 1000.0 * phys.resolved("film_thickness")
        params[P_CA_PEARL] = phys.pearl_capillary
        params[P_PEARL_FRACTION] = phys.pearl_fraction
        params[P_PEARL_SPACING] = phys.pearl_spacing
        params[P_ATTRACT] = phys.trail_attraction
        params[P_CHANNEL] = phys.channelling
        params[[P_WX, P_WY]] = wind @ x_axis, wind @ v_axis
        params[P_GUST] = phys.wind_gust
        params[P_GUST_OMEGA] = 2.0 * math.pi / phys.wind_gust_period
        params[P_GUST_PHASE] = np.random.default_rng([shot.shot.seed, 4_10]).uniform(0, 2 * math.pi)
        params[P_DRAG] = 0.5 * AIR_DENSITY * phys.drag_coefficient
        params[P_HCAP] = (1.0 - math.cos(theta)) / math.sin(theta)
        params[P_MASS_PER_A3] = 1000.0 * float(cap_volume(1.0, self._theta))
        params[P_A_MIN] = SPENT_RADIUS
        params[P_PINNING] = float(phys.pinning)
        params[P_WETTING] = float(phys.wetting)
        params[P_PEARLS] = float(phys.pearls)
        params[P_FOOTPRINT] = float(phys.footprint_samples)
        params[P_AFFINITY_BUMP] = phys.affinity_bump if phys.footprint_samples else 0.0
        spread = phys.resolved("pinning_spread")
        hetero = phys.pinning and phys.pinning_field and spread > 0.0
        params[P_HETERO] = float(hetero)
        params[P_RETENTION_K] = phys.retention_k
        params[P_PIN_LENGTH] = phys.resolved("pinning_length")
        if hetero:
            from .pinning import pinning_field

            field = pinning_field((self.width, self.height), theta_a, theta_r, spread, params[P_PIN_LENGTH],
                                  shot.shot.seed)
            self._cos_a, self._cos_r = field.cos_a, field.cos_r
            params[P_COSR_MEAN] = float(np.mean(field.cos_r))
            params[P_COSR_SD] = max(float(np.std(field.cos_r)), 1e-12)
        else:
            self._cos_a = self._cos_r = np.zeros((1, 1))
            params[P_COSR_SD] = 1.0
        self.params = params
        self.affinity = self._affinity_field(surface)
        spots = np.stack([s.x, s.y, s.x, s.y, s.radius], axis=-1)[:, None, :]
        self._stamp(spots, np.ones(n, dtype=np.int64))

    def _affinity_field(self, surface) -> np.ndarray:
        from . import fields

        phys = self.shot.physics
        shape = surface.normals.shape[:2]  # affinity is sampled by uv, at the bump map's resolution
        maps = [np.ones(shape)]
        if phys.affinity_noise > 0:
            rng = np.random.default_rng([self.shot.shot.seed, 4_2])
            maps.append(fields.noise_affinity(shape, phys.affinity_noise, phys.affinity_correlation, rng))
        if phys.affinity_bump > 0 and not phys.footprint_samples:  # per texel, not per footprint
            maps.append(fields.bump_affinity(surface.normals, phys.affinity_bump))
        if phys.affinity_map:
            maps.append(fields.image_affinity(phys.affinity_map, shape))
        return np.ascontiguousarray(fields.combine_affinity(*maps), dtype=np.float64)

    @property
    def time(self) -> float:
        return (self.frame - 1) / self.shot.shot.fps

    def _stamp(self, segments: np.ndarray, counts: np.ndarray) -> None:
        from .trail import stamp_capsules

        stamp_capsules(self.wetness, segments, counts, self.width, self.height, numba.get_num_threads())

    def step_frame(self) -> int:
        """Advance to the next frame; returns the number of drop-substeps computed."""
        from ..geometry import droplet_mass
        from .fields import dry_in_place, rain_arrivals
        from .merging import merge_overlapping
        from .trail import SEGMENT_FIELDS

        shot, p = self.shot, self.params
        substeps = shot.shot.substeps
        # Rain (4.9): each drop lands at its own time in the frame, on the substep grid; until then it
        # is not on the surface (not alive), and it merges in the substep it lands.
        landing = np.zeros(0, np.int64)
        rain_rows = np.zeros(0, np.int64)
        rx = ry = ra = np.zeros(0)
        if shot.rain.rate > 0:
            rx, ry, ra, rt = rain_arrivals(self._rain_rng, shot.rain.rate, self.width, self.height,
                                           1.0 / shot.shot.fps, shot.rain.radius)
            mass = droplet_mass(ra, self._theta)
            self.water_in += float(np.sum(mass))
            start = len(self.state.id)
            self._add(rx, ry, mass, np.full(len(rx), -1, np.int64))
            rain_rows = np.arange(start, start + len(rx))
            landing = np.minimum((rt / shot.dt).astype(np.int64), substeps - 1)
            self.state.alive[rain_rows] = False
        s = self.state
        n = len(s.id)
        segments = np.empty((n, substeps + 2, SEGMENT_FIELDS))
        segment_count = np.zeros(n, np.int64)
        pearls = np.empty((n, substeps, 3))
        pearl_count = np.zeros(n, np.int64)
        film = np.zeros(n)
        parent_before = self.parent.copy()
        for k in range(substeps):
            s.alive[rain_rows[landing == k]] = True
            physical_step(
                s.x, s.y, s.vx, s.vy, s.mass, s.radius, s.alive, self.hx, self.hy, self.elongation,
                self.pearl_run, s.stamp_x, s.stamp_y, segments, segment_count, pearls, pearl_count, film,
                self._normals, self.wetness, self.affinity, self._cos_a, self._cos_r, p, self.time + k * shot.dt,
            )
            if shot.physics.merging:
                merge_overlapping(s.id, s.x, s.y, s.vx, s.vy, s.mass, s.radius, s.alive, self.parent,
                                  self._theta, 1000.0)
        close_segments(s.x, s.y, s.radius, s.alive, s.stamp_x, s.stamp_y, segments, segment_count)
        if shot.trail.drying_time is not None:
            dry_in_place(self.wetness, 1.0 / shot.shot.fps, shot.trail.drying_time)
        self._stamp(segments, segment_count)
        self.water_left += float(np.sum(film))
        gone = ~s.alive
        absorbed = gone & (self.parent != parent_before)
        ran_off = gone & ~absorbed
        self.water_gone += float(np.sum(s.mass[ran_off]))
        self._retired = self._rows(gone)
        keep = s.alive
        self.state = s.select(keep)
        self.parent, self.elongation = self.parent[keep], self.elongation[keep]
        self.hx, self.hy, self.pearl_run = self.hx[keep], self.hy[keep], self.pearl_run[keep]
        if len(rx):  # where the rain landed is wet
            spots = np.stack([rx, ry, rx, ry, ra], axis=-1)[:, None, :]
            self._stamp(spots, np.ones(len(rx), dtype=np.int64))
        # Pearls (from the drops' tails) join as new drops, at rest, with new ids; one left on another
        # drop merges into it at once (no written frame holds overlapping drops).
        owners = np.repeat(np.arange(n), pearl_count)
        rows = np.concatenate([pearls[i, : pearl_count[i]] for i in range(n)]) if len(owners) else np.empty((0, 3))
        if len(rows):
            first_pearl = len(self.state.id)
            self._add(rows[:, 0], rows[:, 1], rows[:, 2], s.id[owners])
            if shot.physics.merging:
                self._merge_new(first_pearl)
        self.frame += 1
        return n * substeps

    def _merge_new(self, first_new: int) -> None:
        """Merge overlaps after rows from `first_new` on joined; an absorbed new row (a pearl left on a
        drop) leaves no trace, any other absorbed drop is retired in this frame's table."""
        from .merging import merge_overlapping

        s = self.state
        before = s.alive.copy()
        merge_overlapping(s.id, s.x, s.y, s.vx, s.vy, s.mass, s.radius, s.alive, self.parent, self._theta, 1000.0)
        absorbed = before & ~s.alive
        if not absorbed.any():
            return
        old = absorbed.copy()
        old[first_new:] = False
        extra = self._rows(old)
        self._retired = extra if self._retired is None else {k: np.concatenate([self._retired[k], extra[k]])
                                                             for k in extra}
        keep = ~absorbed
        self.state = s.select(keep)
        self.parent, self.elongation = self.parent[keep], self.elongation[keep]
        self.hx, self.hy, self.pearl_run = self.hx[keep], self.hy[keep], self.pearl_run[keep]

    def _add(self, x, y, mass, parent) -> None:
        """New drops at rest (pearls, rain), with the next ids."""
        from ..geometry import contact_radius_from_mass
        from .dynamics import DropletState

        k = len(x)
        if not k:
            return
        radius = contact_radius_from_mass(mass, self._theta)
        zeros = np.zeros(k)
        new = DropletState(
            id=np.arange(self.next_id, self.next_id + k, dtype=np.int64), x=np.asarray(x, float),
            y=np.asarray(y, float), vx=zeros.copy(), vy=zeros.copy(), radius=radius, mass=np.asarray(mass, float),
            alive=np.ones(k, bool), stamp_x=np.asarray(x, float).copy(), stamp_y=np.asarray(y, float).copy(),
        )
        self.next_id += k
        s = self.state
        self.state = type(s)(**{f: np.concatenate([getattr(s, f), getattr(new, f)]) for f in vars(s)})
        self.parent = np.concatenate([self.parent, parent])
        self.elongation = np.concatenate([self.elongation, np.ones(k)])
        self.hx = np.concatenate([self.hx, np.full(k, self._down[0])])
        self.hy = np.concatenate([self.hy, np.full(k, self._down[1])])
        self.pearl_run = np.concatenate([self.pearl_run, np.zeros(k)])

    def _rows(self, which: np.ndarray) -> dict[str, np.ndarray]:
        s = self.state
        return {
            "id": s.id[which], "x": s.x[which], "y": s.y[which], "vx": s.vx[which], "vy": s.vy[which],
            "radius": s.radius[which], "mass": s.mass[which], "alive": s.alive[which],
            "parent": self.parent[which], "elongation": self.elongation[which],
            "hx": self.hx[which], "hy": self.hy[which],
        }

    def drop_mass(self) -> float:
        """Water in the live drops, kg."""
        return float(np.sum(self.state.mass))

    def frame_arrays(self) -> dict[str, np.ndarray]:
        """This frame's drop table (model.md 7) with shape and lineage: live drops, then those that
        just left (ran off, merged into another, or spread into their film)."""
        from ..geometry import surface_point

        live = self._rows(np.ones(len(self.state.id), bool))
        rows = live if self._retired is None else {k: np.concatenate([live[k], self._retired[k]]) for k in live}
        x_axis, v_axis = self._axes
        uv = np.stack([rows["x"] / self.width, rows["y"] / self.height], axis=-1)
        return {
            "id": rows["id"],
            "uv": uv,
            "position": surface_point(self.shot.surface, uv),
            "velocity": rows["vx"][:, None] * x_axis + rows["vy"][:, None] * v_axis,
            "radius": rows["radius"],
            "mass": rows["mass"],
            "alive": rows["alive"],
            "elongation": rows["elongation"],
            "heading": rows["hx"][:, None] * x_axis + rows["hy"][:, None] * v_axis,
            "parent": rows["parent"],
        }
