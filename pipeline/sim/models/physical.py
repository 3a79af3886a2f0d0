"""`model = "physical"`: sliding drops as real physics has them (model.md section 4).

The bump normal still steers (the paper's Gram-Schmidt direction, eq. 2), but resistance is the
friction of a sliding drop, F(U) = F0 + beta w eta U against the velocity (Li et al. 2023), held
static by the Furmidge retention F0 = k gamma w (cos theta_r - cos theta_a) (4.3, 4.4). Per substep:

    F   = tangent part of d (eq. 2, gravity + wind) + channelling + trail attraction
    static: if |v + F dt / m| <= F0 dt / m the drop stays (or comes to) rest
    else:   m dv/dt = F - F0 d^ - beta w eta v, integrated exactly over the substep with F taken
            at the predicted midpoint (exponential integrator: exact terminal speed, 2nd order)

then the drop leaves a film and shrinks (4.5), sheds pearls above the critical capillary number
(4.6) and lengthens along its heading (5). With the heterogeneous pinning field (4.13) F0 is the
Furmidge integral over the contact line (`pinning.contact_line_force`), whose part across the motion
pulls the drop sideways, and pearls pinch off at defects (4.14). The written trail is the film the
contact line swept (section 6, `tracks`); the drops feel the wetted ground (`wetted`, 4.7). Merging
(4.8) runs between substeps, where rain (4.9) lands on its own substep; drying (4.11) between frames, in
`PhysicalSimulation.step_frame`. Every drop is independent within a
substep, so the kernel is deterministic at any thread count. Surface frame as in `sim.state`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from ...geometry import AIR_DENSITY, WATER_DENSITY, cap_volume, contact_radius_from_mass, droplet_mass
from ...io.simframes import Column
from ...texels import resample_bilinear, texel_centres
from .. import fields
from ..airflow import car_velocity, critical_drag_coefficient, plane_rain_gain, rain_velocity
from ..fields import dry_in_place, footprint_bumpiness, footprint_bumpiness_metric, rain_arrivals
from ..merging import merge_overlapping
from ..pinning import (
    MAX_SAMPLES,
    MIN_SAMPLES,
    contact_line_force,
    contact_line_force_metric,
    pinning_field,
    true_to_chart,
)
from ..sampling import (
    across_pole,
    chart_move,
    chart_off,
    sample_air,
    sample_chart,
    sample_metric,
    sample_normal,
    sample_scalar,
)
from ..simulation import (
    FATE_DETACHED,
    FATE_MERGED,
    FATE_OFF_EDGE,
    FATE_SPENT,
    FATE_WIPED,
    ModelSimulation,
    chart_field,
    local_gravity,
    merge_across_poles,
    merge_across_seam,
    seam_images,
    surface_axes,
)
from ..state import DropletState, initial_arrays, uniform_by_area
from ..tracks import EDGE_REACH, dry_floor, stamp_tracks
from ..trail import FASTMATH, SEGMENT_FIELDS, close_segments, emit, stamp_capsules
from ..truetrail import stamp_capsules_true, stamp_tracks_true


class Params(NamedTuple):
    """The kernel's constants, by name (numba passes a NamedTuple of floats as a typed record)."""

    width: float
    height: float
    gx: float
    gy: float
    gz: float
    dt: float
    gamma: float
    eta: float
    beta: float
    retention: float
    wet_retention: float
    film: float
    ca_pearl: float
    pearl_fraction: float
    pearl_spacing: float
    attract: float
    channel: float
    wx: float
    wy: float
    gust: float
    gust_omega: float
    gust_phase: float
    drag: float
    hcap: float
    air: float  # a moving car's air on (4.10): steady, added to the gusting wind
    ax: float  # the car's air along +u and +v on a plane, m/s
    ay: float
    mass_per_a3: float
    a_min: float
    pinning: float
    wetting: float
    pearls: float
    footprint: float
    affinity_bump: float
    hetero: float  # heterogeneous pinning on (4.13)
    retention_k: float
    pin_length: float  # correlation length of the pinning field, metres
    cosr_mean: float  # mean and standard deviation of cos theta_r over the field (4.14)
    cosr_sd: float
    curved: float  # gravity, wind and curvature read per drop from the chart field (model.md 1)
    wrap_u: float  # u wraps round (a cylinder's seam): a drop crossing it goes on from the other side
    detach: float  # what the contact line holds against a pull off the surface, N per metre of a (4.15)
    metric: float  # not developable: velocities in the orthonormal frame, moves by J^-1, transported (model.md 1)
    wrap_v: float  # v wraps round (a mesh tube whose seam runs along u), as wrap_u
    poles: float  # v = 0 and 1 are poles: a drop crossing one comes out at u + 1/2, heading back


class PhysicalState(DropletState):
    """The shared columns plus what this model carries per drop."""

    COLUMNS = (
        *DropletState.COLUMNS,
        Column("parent", np.int64),  # the drop it merged into or was shed from, -1 for none
        Column("elongation", np.float64),  # footprint length over width, >= 1
        Column("hx", np.float64),  # unit heading, surface frame
        Column("hy", np.float64),
        Column("pearl_run", np.float64),  # metres slid since the last pearl
    )

# Heterogeneous pearling (4.14): a cornered tail pinches off where its receding line crosses a defect
# that pins it this many standard deviations beyond the mean (cos theta_r above), and not again within
# its own contact radius; the pearl's size scales with the defect's strength within these bounds.
PEARL_DEFECT = 1.0
PEARL_SIZE_BOUNDS = (0.5, 2.0)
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
    width = p.width
    height = p.height
    ax = 0.0
    ay = 0.0
    for k in range(RIM_SAMPLES):
        phi = 2.0 * math.pi * k / RIM_SAMPLES
        cx = math.cos(phi)
        cy = math.sin(phi)
        wk = sample_scalar(wetness, (px + a * cx) / width, (py + a * cy) / height)
        ax += wk * cx
        ay += wk * cy
    arc = p.gamma * p.attract * 2.0 * math.pi * a / RIM_SAMPLES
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
    width = p.width
    height = p.height
    total = 0.0
    for k in range(3):
        c = math.cos((k - 1) * 0.25 * math.pi)
        sn = math.sin((k - 1) * 0.25 * math.pi)
        dx = hx * c - hy * sn
        dy = hx * sn + hy * c
        total += min(1.0, sample_scalar(wetness, (px + reach * dx) / width, (py + reach * dy) / height))
    return total / 3.0


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def _advance(px, py, ux, uy, m, a, dt, normals, p, wind2, wind_x, wind_y, extra_x, extra_y, retention, field, gust):
    """One piece of a substep: (x, y, vx, vy) after dt seconds of the module header's equations."""
    width = p.width
    height = p.height
    gamma = p.gamma
    w = 2.0 * a
    # The bump force is taken at the piece's predicted midpoint: second order in dt.
    um = (px + 0.5 * dt * ux) / width
    vm = (py + 0.5 * dt * uy) / height
    if p.metric > 0.0:
        mx, my, _, _ = chart_move(field, px, py, 0.5 * dt * ux, 0.5 * dt * uy, width, height)
        um = mx / width
        vm = my / height
    gx = p.gx
    gy = p.gy
    gz = p.gz
    if p.curved > 0.0:  # gravity and wind in the local frame there (model.md 1), at the same midpoint
        gx, gy, gz, lwx, lwy, _, _, _ = sample_chart(field, um, vm)
        wind_x = lwx * gust
        wind_y = lwy * gust
        if p.air > 0.0:
            air_x, air_y = sample_air(field, um, vm)
            wind_x += air_x
            wind_y += air_y
        wind2 = math.sqrt(wind_x * wind_x + wind_y * wind_y)
    # Driving force: gravity (and wind) made tangent to the bump (eq. 2), then kept on the plane.
    fx = m * gx + p.drag * (w * a * p.hcap) * wind2 * wind_x
    fy = m * gy + p.drag * (w * a * p.hcap) * wind2 * wind_y
    fz = m * gz
    nx, ny, nz = sample_normal(normals, um, vm)
    fn = fx * nx + fy * ny + fz * nz
    drive_x = fx - fn * nx
    drive_y = fy - fn * ny
    if p.channel > 0.0:  # -k gamma a grad(h), grad(h) = -(n_x, n_y) / n_z (4.12)
        drive_x += p.channel * gamma * a * nx / nz
        drive_y += p.channel * gamma * a * ny / nz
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
        c = p.beta * w * p.eta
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
            if p.metric > 0.0:
                qx, qy, _, _ = chart_move(field, px, py, 0.5 * dt * ux, 0.5 * dt * uy, width, height)
        else:
            ramp = (1.0 - decay) / rate
            qx = px + sx * dt + (ux - sx) * ramp
            qy = py + sy * dt + (uy - sy) * ramp
            tx = nvx
            ty = nvy
            if p.metric > 0.0:  # true metres in the frame: J^-1 in the chart, the velocity carried along
                qx, qy, c, sn = chart_move(field, px, py, sx * dt + (ux - sx) * ramp, sy * dt + (uy - sy) * ramp,
                                           width, height)
                tx = nvx * c + nvy * sn
                ty = nvy * c - nvx * sn
    return qx, qy, tx, ty


@numba.njit(cache=True, parallel=True, error_model="numpy", fastmath=FASTMATH)
def physical_step(
    x, y, vx, vy, mass, radius, alive, hx, hy, elongation, pearl_run, stamp_x, stamp_y,
    segments, segment_count, pearls, pearl_count, film, normals, wetness, affinity, cos_a, cos_r, p, t,
    field, outline, fate,
) -> None:
    """One substep of every live drop, in place (see the module header for the equations).

    segments (n, capacity, 5) and segment_count (n,): trail capsules as in `paper.advance_frame`;
    pearls (n, capacity, 3) rows (x, y, mass) and pearl_count (n,): pearls shed this frame;
    film (n,): mass each drop left behind this frame (kg); wetness, affinity: (rows, cols) maps;
    cos_a, cos_r: the pinning field (4.13, read when p.hetero); p: the constants (`Params`);
    t: the time at the start of the substep, seconds; field: the chart field (read when p.curved);
    fate (n,) int8: set for each drop that leaves (2 off an edge, 3 spread into its film, 4 detached).
    """
    n = x.shape[0]
    width = p.width
    height = p.height
    dt = p.dt
    gamma = p.gamma
    seg_capacity = segments.shape[1]
    pearl_capacity = pearls.shape[1]
    gust = 1.0 + p.gust * math.sin(p.gust_omega * t + p.gust_phase)
    wind_x = p.wx * gust
    wind_y = p.wy * gust
    if p.air > 0.0:
        wind_x += p.ax
        wind_y += p.ay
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
        if p.pinning > 0.0:
            factor = sample_scalar(affinity, u, v)
            if p.footprint > 0.0 and p.affinity_bump > 0.0:
                if p.metric > 0.0:  # the true contact circle: an ellipse in the chart
                    jxx, jxy, jyy, _, _ = sample_metric(field, u, v)
                    bump = footprint_bumpiness_metric(normals, u, v, a, jxx, jxy, jyy, width, height,
                                                      int(p.footprint))
                else:
                    bump = footprint_bumpiness(normals, u, v, a / width, a / height, int(p.footprint))
                factor *= 1.0 + p.affinity_bump * bump
            retention = p.retention * gamma * w * factor
        hetero = p.pinning > 0.0 and p.hetero > 0.0
        samples = MIN_SAMPLES
        jxx, jxy, jyy = 1.0, 0.0, 1.0  # the metric at the drop (read on the metric path only)
        if hetero:  # contact-line samples at most half a correlation length apart (pinning.line_samples)
            samples = int(math.ceil(2.0 * math.pi * a / (0.5 * p.pin_length)))
            samples = min(MAX_SAMPLES, max(MIN_SAMPLES, samples + samples % 2))
        gx0 = p.gx
        gy0 = p.gy
        if p.curved > 0.0:
            gx0, gy0, _, _, _, _, _, _ = sample_chart(field, u, v)
        g_in_plane = math.sqrt(gx0 ** 2 + gy0 ** 2)
        tail_z = 0.0
        # The bump map's force varies texel by texel: a substep is cut into pieces that each move
        # the drop at most one bump texel, so the result converges with the map, not with dt
        # (at 10 substeps a fast drop crosses several texels per substep).
        reach_v = math.sqrt(ux * ux + uy * uy) + 2.0 * math.sqrt(p.gx ** 2 + p.gy ** 2 + p.gz ** 2) * dt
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
            if p.attract > 0.0:
                pull_x, pull_y = _attraction(wetness, qx, qy, tx, ty, a, p)
            held = retention
            if hetero:
                # Furmidge over the contact line (4.13): moving, along the velocity; at rest, along
                # the fall line (where it would go). Moving, the line's sideways pull steers it.
                if moving > 0.0:
                    ex = tx / moving
                    ey = ty / moving
                elif g_in_plane > 0.0:
                    ex = gx0 / g_in_plane
                    ey = gy0 / g_in_plane
                else:
                    ex = heading_x
                    ey = heading_y
                if p.metric > 0.0:  # the contact circle in true metres (J^-1 at the drop)
                    jxx, jxy, jyy, _, _ = sample_metric(field, qx / width, qy / height)
                    eff, side = contact_line_force_metric(cos_a, cos_r, qx, qy, a, ex, ey, width, height,
                                                          samples, jxx, jxy, jyy, p.wrap_u > 0.0,
                                                          p.wrap_v > 0.0)
                else:
                    eff, side = contact_line_force(cos_a, cos_r, qx, qy, a, ex, ey, width, height, samples)
                scale = p.retention_k * gamma * w * factor
                held = scale * max(eff, 0.0)
                if moving > 0.0:
                    pull_x -= scale * side * ey
                    pull_y += scale * side * ex
                    # The tail's receding line: how strongly the ground right behind it pins (4.14).
                    if p.metric > 0.0:
                        bx, by = true_to_chart(-a * ex, -a * ey, jxx, jxy, jyy)
                        cr = sample_scalar(cos_r, (qx + bx) / width, (qy + by) / height)
                    else:
                        cr = sample_scalar(cos_r, (qx - a * ex) / width, (qy - a * ey) / height)
                    tail_z = max(tail_z, (cr - p.cosr_mean) / p.cosr_sd)
            if held > 0.0 and p.wet_retention > 0.0:
                held *= 1.0 - p.wet_retention * _wet_ahead(wetness, qx, qy, heading_x, heading_y, a + 1.5 * texel, p)
            qx, qy, tx, ty = _advance(
                qx, qy, tx, ty, m, a, h, normals, p, wind2, wind_x, wind_y, pull_x, pull_y, held, field, gust
            )
        vx[i] = tx
        vy[i] = ty
        x[i] = qx
        y[i] = qy
        step = math.sqrt((qx - px) ** 2 + (qy - py) ** 2)
        if p.metric > 0.0:  # the true length, the metric taken where it started (first order)
            jxx, jxy, jyy, _, _ = sample_metric(field, u, v)
            step = math.sqrt(((qx - px) * jxx + (qy - py) * jxy) ** 2 + ((qy - py) * jyy) ** 2)
        new_speed = math.sqrt(tx * tx + ty * ty)
        if new_speed > 0.0:
            hx[i] = tx / new_speed
            hy[i] = ty / new_speed
        capillary = p.eta * new_speed / gamma
        elongation[i] = 1.0 + (ELONGATION_MAX - 1.0) * min(1.0, capillary / p.ca_pearl)
        # Wetting: the film left over the path (4.5).
        if p.wetting > 0.0 and step > 0.0:
            lost = min(m, p.film * w * step)
            m -= lost
            film[i] += lost
        # Pearls from the tail above the critical capillary number (4.6).
        if p.pearls > 0.0 and capillary > p.ca_pearl:
            pearl_run[i] += step
            if hetero:  # pinch-off where the cornered tail crosses a defect, at most once per radius
                pinch = tail_z >= PEARL_DEFECT and pearl_run[i] >= a
                size = min(PEARL_SIZE_BOUNDS[1], max(PEARL_SIZE_BOUNDS[0], tail_z / PEARL_DEFECT))
            else:
                pinch = pearl_run[i] >= p.pearl_spacing * a
                size = 1.0
            if pinch and pearl_count[i] < pearl_capacity:
                shed = p.pearl_fraction * size * m
                k = pearl_count[i]
                # Left just behind the tail, clear of the drop's contact line (so it does not
                # merge straight back): centre distance a + its own radius, and a hair more.
                behind = 1.02 * (a + (shed / p.mass_per_a3) ** (1.0 / 3.0))
                pearls[i, k, 0] = qx - hx[i] * behind
                pearls[i, k, 1] = qy - hy[i] * behind
                if p.metric > 0.0:  # behind it on the surface, kept off the poles
                    bx, by, _, _ = chart_move(field, qx, qy, -hx[i] * behind, -hy[i] * behind, width, height)
                    pearls[i, k, 0] = bx - width * math.floor(bx / width)
                    pearls[i, k, 1] = min(max(by, 0.0), height)
                pearls[i, k, 2] = shed
                pearl_count[i] = k + 1
                m -= shed
                pearl_run[i] = 0.0
        else:
            pearl_run[i] = 0.0
        mass[i] = m
        a = (m / p.mass_per_a3) ** (1.0 / 3.0) if m > 0.0 else 0.0
        radius[i] = a
        if p.poles > 0.0:
            cx, cy, crossed = across_pole(qx, qy, width, height)
            if crossed:  # its trail runs to the pole; it goes on from the other side, heading away
                count = segment_count[i]
                if count < seg_capacity - 1:
                    emit(segments, i, count, stamp_x[i], stamp_y[i], qx, qy, max(a, p.a_min))
                    segments[i, count, SEGMENT_FIELDS] = max(a / math.sqrt(elongation[i]), p.a_min)
                    segment_count[i] = count + 1
                qx = cx
                qy = cy
                tx = -tx
                ty = -ty
                x[i] = qx
                y[i] = qy
                vx[i] = tx
                vy[i] = ty
                hx[i] = -hx[i]
                hy[i] = -hy[i]
                stamp_x[i] = qx
                stamp_y[i] = qy
        off = (p.wrap_v == 0.0 and (qy < 0.0 or qy > height)) or (p.wrap_u == 0.0 and (qx < 0.0 or qx > width))
        off = off or (p.curved > 0.0 and chart_off(outline, qx / width, qy / height))  # off a mesh's faces
        spent = a < p.a_min
        if spent:  # spread into its film
            film[i] += m
            mass[i] = 0.0
        detached = False
        if p.detach > 0.0 and not (off or spent):  # let go (4.15): m (kappa v^2 + g . n) against p.detach a
            g_n = p.gz
            bend = 0.0
            if p.curved > 0.0:
                _, _, g_n, _, _, kxx, kxy, kyy = sample_chart(field, qx / width, qy / height)
                bend = kxx * tx * tx + 2.0 * kxy * tx * ty + kyy * ty * ty
            detached = m * (bend + g_n) > p.detach * a
        # Trail capsules, as in the paper model: whenever the drop has moved its contact radius (a, the
        # wetted ground). Column SEGMENT_FIELDS carries the half width the contact line sweeps across the
        # heading for the film: the footprint's, a / sqrt(e) (an elongated drop of the same contact area
        # is narrower across its motion; sections 5, 6).
        lx = stamp_x[i]
        ly = stamp_y[i]
        count = segment_count[i]
        reach = max(a, p.a_min)
        gone = off or spent or detached
        if gone or ((qx - lx) ** 2 + (qy - ly) ** 2 >= reach * reach and count < seg_capacity - 1):
            emit(segments, i, count, lx, ly, qx, qy, reach)
            segments[i, count, SEGMENT_FIELDS] = max(a / math.sqrt(elongation[i]), p.a_min)
            segment_count[i] = count + 1
            stamp_x[i] = qx
            stamp_y[i] = qy
        if gone:
            alive[i] = False
            fate[i] = FATE_DETACHED if detached else (FATE_SPENT if spent else FATE_OFF_EDGE)
        elif p.wrap_u > 0.0 and (qx < 0.0 or qx >= width):  # across the seam: the same drop, its trail continues
            shift = width if qx < 0.0 else -width
            if p.poles > 0.0:  # near a pole a step can go round more than once
                shift = -width * math.floor(qx / width)
            x[i] = qx + shift
            stamp_x[i] += shift
        if not gone and p.wrap_v > 0.0 and (qy < 0.0 or qy >= height):  # across a seam along u, likewise
            shift = height if qy < 0.0 else -height
            y[i] = qy + shift
            stamp_y[i] += shift


# --- the simulation of a shot under this model ---------------------------------------------------


def detach_hold(phys, theta_r: float) -> float:
    """N per metre of contact radius: the most a contact line holds against a pull off the surface,
    c 2 pi gamma sin(theta_r) (Tate's law on the drop's own contact circle, times Harkins and
    Brown's factor c = detach_factor; model.md 4.15)."""
    return phys.detach_factor * 2.0 * math.pi * phys.surface_tension * math.sin(math.radians(theta_r))


class PhysicalSimulation(ModelSimulation):
    """A shot's drops, trail and water budget under `model = "physical"`, a frame at a time.

    Between substeps overlapping drops merge (4.8), raindrops land on their substep and merge there
    (4.9); between frames pearls join as new drops with new ids (4.6; one left on a drop merges into
    it at once) and the trail dries (4.11). With `pinning_field` the retention is the Furmidge
    integral over the contact line of a seeded contact-angle field (4.13, `pinning`). `water_left` (kg) is the film left
    behind, `water_gone` (kg) what ran off the surface: drops + water_left + water_gone = water_in.
    """

    model = "physical"

    def __init__(self, shot, surface):
        super().__init__(shot, surface)
        phys = shot.physics
        rng = np.random.default_rng(shot.shot.seed)
        base = initial_arrays(shot, rng)
        self._theta = shot.droplets.contact_angle
        n = len(base["id"])
        x_axis, v_axis, normal = surface_axes(shot)
        gravity = local_gravity(shot)
        down = np.array(gravity[:2])
        down = down / np.linalg.norm(down) if np.linalg.norm(down) > 0 else np.array([0.0, -1.0])
        self._down = down
        self.state = PhysicalState(**base, **self._new_columns(np.full(n, -1, np.int64)))
        self._rain_rng = np.random.default_rng([shot.shot.seed, 4_9])  # rain: a stream of its own
        self.next_id = n
        if shot.rain.beads:  # static beads, scattered over the whole surface
            lo, hi = shot.rain.bead_radius
            if self.kind.developable:
                bx = rng.uniform(0.0, self.width, shot.rain.beads)
                by = rng.uniform(0.0, self.height, shot.rain.beads)
            else:  # uniform over the true area
                bx, by = uniform_by_area(self.kind, rng, shot.rain.beads, (0.0, 1.0), (0.0, 1.0))
            radius = rng.uniform(lo, hi, shot.rain.beads)
            self._add(bx, by, droplet_mass(radius, self._theta), np.full(len(bx), -1, np.int64))
        if phys.merging:  # beads scattered onto each other or onto a drop are one drop from the start
            s = self.state
            self._merge_field = None if self.kind.developable else chart_field(shot)
            self._merge(s)
            self.state = s.select(s.alive.copy())
            self.state.parent[:] = -1
        s = self.state
        self.water_in = float(np.sum(s.mass))
        self.water_left = 0.0
        self.water_gone = 0.0
        self.water_detached = 0.0
        theta_a, theta_r = phys.angles()
        theta = math.radians(self._theta)
        wind = np.asarray(phys.wind, dtype=np.float64)
        moving = shot.vehicle.speed > 0
        self._car = car_velocity(shot) if moving else np.zeros(3)
        retention = phys.retention_k * (math.cos(math.radians(theta_r)) - math.cos(math.radians(theta_a)))
        # A moving car's air (wind - v_car, the car's part steady) drags with the coefficient that puts
        # depinning on a level plate at the critical Weber number (4.10); the wind alone keeps its own.
        drag_coefficient = (critical_drag_coefficient(shot.vehicle.critical_weber, retention, self._theta)
                            if moving else phys.drag_coefficient)
        spread = phys.resolved("pinning_spread")
        length = phys.resolved("pinning_length")
        hetero = phys.pinning and phys.pinning_field and spread > 0.0
        cosr_mean, cosr_sd = 0.0, 1.0
        self._cos_a = self._cos_r = np.zeros((1, 1))
        if hetero:  # the surface's contact-angle field (4.13), seeded by the shot
            # Off a developable chart the field is drawn over the surface's world points (true lengths).
            world = None if self.kind.developable else self.kind.point
            pf = pinning_field((self.width, self.height), theta_a, theta_r, spread, length, shot.shot.seed, world)
            self._cos_a, self._cos_r = pf.cos_a, pf.cos_r
            cosr_mean, cosr_sd = float(np.mean(pf.cos_r)), max(float(np.std(pf.cos_r)), 1e-12)
        self.params = Params(
            width=float(self.width),
            height=float(self.height),
            gx=gravity[0],
            gy=gravity[1],
            gz=gravity[2],
            dt=float(shot.dt),
            gamma=float(phys.surface_tension),
            eta=float(phys.viscosity),
            beta=float(phys.resolved("friction_beta")),
            retention=float(retention),
            wet_retention=float(phys.wet_retention),
            film=float(WATER_DENSITY * phys.resolved("film_thickness")),
            ca_pearl=float(phys.pearl_capillary),
            pearl_fraction=float(phys.pearl_fraction),
            pearl_spacing=float(phys.pearl_spacing),
            attract=float(phys.trail_attraction),
            channel=float(phys.channelling),
            wx=float(wind @ x_axis),
            wy=float(wind @ v_axis),
            gust=float(phys.wind_gust),
            gust_omega=float(2.0 * math.pi / phys.wind_gust_period),
            gust_phase=float(np.random.default_rng([shot.shot.seed, 4_10]).uniform(0, 2 * math.pi)),
            drag=float(0.5 * AIR_DENSITY * drag_coefficient),
            hcap=float((1.0 - math.cos(theta)) / math.sin(theta)),
            air=float(moving),
            ax=float(-self._car @ x_axis),
            ay=float(-self._car @ v_axis),
            mass_per_a3=float(WATER_DENSITY * float(cap_volume(1.0, self._theta))),
            a_min=float(SPENT_RADIUS),
            pinning=float(phys.pinning),
            wetting=float(phys.wetting),
            pearls=float(phys.pearls),
            footprint=float(phys.footprint_samples),
            affinity_bump=float(phys.affinity_bump if phys.footprint_samples else 0.0),
            hetero=float(hetero),
            retention_k=float(phys.retention_k),
            pin_length=float(length),
            cosr_mean=cosr_mean,
            cosr_sd=cosr_sd,
            curved=float(self.kind.curved),
            wrap_u=float(self.kind.wraps_u),
            wrap_v=float(self.kind.wraps_v),
            detach=float(detach_hold(phys, theta_r) if phys.detachment else 0.0),
            metric=float(not self.kind.developable),
            poles=float(self.kind.poles),
        )
        self._field = chart_field(shot, phys.wind, tuple(-self._car))
        self._merge_field = None if self.kind.developable else self._field  # true distances (4.8)
        self._rain_gain, self._rain_from = self._rain_geometry()
        self.affinity = self._affinity_field(surface)
        self.wetted = np.zeros_like(self.wetness)  # the ground the contact line reads as wet (_stamp)
        self._stamp_spots(s.x, s.y, s.radius)

    def wettability(self) -> np.ndarray | None:
        """(cos theta_r - mean) / sd of the pinning field (4.13) at the wetness map's texels, float32
        (the render reads it beside every frame's wetness); None without the field."""
        if not self.params.hetero:
            return None
        z = (self._cos_r - self.params.cosr_mean) / self.params.cosr_sd
        return resample_bilinear(z, self.wetness.shape).astype(np.float32)

    def _stamp(self, segments: np.ndarray, counts: np.ndarray) -> None:
        """Rows (x0, y0, x1, y1, a[, half width]). Two maps (section 6): `wetted`, the ground the contact
        line has wetted (capsules of radius a, as the paper's trail: what trail attraction and wet
        retention read, 4.7), and `wetness`, the film the swept track leaves (written and rendered):
        footprint-wide across the heading, thinner at the edges, ragged where the field pins."""
        threads = numba.get_num_threads()
        segments, counts = seam_images(self.kind, segments, counts, self.width, self.height)
        true = not self.kind.developable  # true widths by the chart's metric (model.md 1, 6)
        if true:
            stamp_capsules_true(self.wetted, segments, counts, self.width, self.height, threads, self._field)
        else:
            stamp_capsules(self.wetted, segments, counts, self.width, self.height, threads)
        tracks = segments
        if segments.shape[2] == SEGMENT_FIELDS:  # spots: round, the half width is a
            tracks = np.concatenate([segments, segments[:, :, 4:5]], axis=2)
        tracks = np.ascontiguousarray(np.concatenate([tracks[:, :, :4], tracks[:, :, 5:6]], axis=2))
        reach = EDGE_REACH if self.params.hetero else 0.0
        if true:
            stamp_tracks_true(self.wetness, tracks, counts, self.width, self.height, threads, self._cos_r,
                              self.params.cosr_mean, self.params.cosr_sd, reach, self._field)
        else:
            stamp_tracks(self.wetness, tracks, counts, self.width, self.height, threads,
                         self._cos_r, self.params.cosr_mean, self.params.cosr_sd, reach)

    def _merge(self, s) -> None:
        """Merging (4.8) in place: overlapping drops coalesce, across a seam too; on a chart that is
        not developable by their true distance (`merge_overlapping`'s metric)."""
        field, size = self._merge_field, (self.width, self.height)
        merge_overlapping(s.id, s.x, s.y, s.vx, s.vy, s.mass, s.radius, s.alive, s.parent, self._theta,
                          WATER_DENSITY, field, size)
        if self.kind.wraps_u:
            merge_across_seam(s, self.width, self._theta, WATER_DENSITY, field, self.height)
        if self.kind.wraps_v:  # a mesh whose v wraps: the seam along u
            merge_across_seam(s, self.width, self._theta, WATER_DENSITY, field, self.height, axis=1)
        if self.kind.poles:  # drops on either side of a pole (the chart reads them too far apart)
            merge_across_poles(s, self.width, self.height, self._theta, WATER_DENSITY)

    def _new_columns(self, parent: np.ndarray) -> dict[str, np.ndarray]:
        """This model's columns of drops that appear at rest: round, heading down the slope."""
        k = len(parent)
        return dict(
            parent=parent, elongation=np.ones(k), hx=np.full(k, self._down[0]), hy=np.full(k, self._down[1]),
            pearl_run=np.zeros(k),
        )

    def _affinity_field(self, surface) -> np.ndarray:
        phys = self.shot.physics
        shape = surface.normals.shape[:2]  # affinity is sampled by uv, at the bump map's resolution
        maps = [np.ones(shape)]
        if phys.affinity_noise > 0:
            rng = np.random.default_rng([self.shot.shot.seed, 4_2])
            if self.kind.developable:
                maps.append(fields.noise_affinity(shape, phys.affinity_noise, phys.affinity_correlation, rng))
            else:  # over the surface's points: the correlation a true length (texels of the mean size)
                texel = math.sqrt(self.width / shape[1] * self.height / shape[0])
                points = self.kind.point(texel_centres(*shape))
                maps.append(fields.noise_affinity_over(points, shape, phys.affinity_noise,
                                                       phys.affinity_correlation * texel, rng))
        if phys.affinity_bump > 0 and not phys.footprint_samples:  # per texel, not per footprint
            maps.append(fields.bump_affinity(surface.normals, phys.affinity_bump))
        if phys.affinity_map:
            maps.append(fields.image_affinity(phys.affinity_map, shape))
        return np.ascontiguousarray(fields.combine_affinity(*maps), dtype=np.float64)

    def step_frame(self) -> int:
        """Advance to the next frame; returns the number of drop-substeps computed."""
        shot, p = self.shot, self.params
        substeps = shot.shot.substeps
        # Rain (4.9): each drop lands at its own time in the frame, on the substep grid; until then it
        # is not on the surface (not alive), and it merges in the substep it lands.
        landing = np.zeros(0, np.int64)
        rain_rows = np.zeros(0, np.int64)
        rx = ry = ra = np.zeros(0)
        if shot.rain.condensation > 0:
            self._condense(1.0 / shot.shot.fps)
        if shot.rain.rate > 0:
            rate = shot.rain.rate * self._rain_gain  # exactly rain.rate parked (gain 1.0)
            rx, ry, ra, rt = rain_arrivals(self._rain_rng, rate, self.width, self.height,
                                           1.0 / shot.shot.fps, shot.rain.radius)
            rx, ry, ra, rt = self._on_the_sky_side(rx, ry, ra, rt)
            mass = droplet_mass(ra, self._theta)
            self.water_in += float(np.sum(mass))
            start = len(self.state)
            self._add(rx, ry, mass, np.full(len(rx), -1, np.int64))
            rain_rows = np.arange(start, start + len(rx))
            landing = np.minimum((rt / shot.dt).astype(np.int64), substeps - 1)
            self.state.alive[rain_rows] = False
        s = self.state
        n = len(s)
        segments = np.empty((n, substeps + 2, SEGMENT_FIELDS + 1))  # + the swept half width (_stamp)
        segment_count = np.zeros(n, np.int64)
        pearls = np.empty((n, substeps, 3))
        pearl_count = np.zeros(n, np.int64)
        film = np.zeros(n)
        parent_before = s.parent.copy()
        for k in range(substeps):
            s.alive[rain_rows[landing == k]] = True
            physical_step(
                s.x, s.y, s.vx, s.vy, s.mass, s.radius, s.alive, s.hx, s.hy, s.elongation,
                s.pearl_run, s.stamp_x, s.stamp_y, segments, segment_count, pearls, pearl_count, film,
                self._normals, self.wetted, self.affinity, self._cos_a, self._cos_r, p, self.time + k * shot.dt,
                self._field, self._outline, s.fate,
            )
            if shot.physics.merging:
                self._merge(s)
            if self.obstacles:
                self._obstruct(s, k)
        before = segment_count.copy()
        close_segments(s.x, s.y, s.radius, s.alive, s.stamp_x, s.stamp_y, segments, segment_count)
        closed = np.flatnonzero(segment_count > before)
        segments[closed, segment_count[closed] - 1, SEGMENT_FIELDS] = np.maximum(
            s.radius[closed] / np.sqrt(s.elongation[closed]), SPENT_RADIUS)
        if shot.trail.drying_time is not None:  # the film thins everywhere; where it was thin, it is gone
            dry_in_place(self.wetted, 1.0 / shot.shot.fps, shot.trail.drying_time)
            dry_in_place(self.wetness, 1.0 / shot.shot.fps, shot.trail.drying_time)
            dry_floor(self.wetness)
        self._stamp(segments, segment_count)
        self.water_left += float(np.sum(film))
        gone = ~s.alive
        absorbed = gone & (s.parent != parent_before)
        s.fate[absorbed] = FATE_MERGED
        detached = gone & (s.fate == FATE_DETACHED)
        ran_off = gone & ~absorbed & ~detached & (s.fate != FATE_WIPED)
        self.water_gone += float(np.sum(s.mass[ran_off]))
        self.water_detached += float(np.sum(s.mass[detached]))
        self.retired = s.select(gone)
        self.state = s.select(s.alive)
        if len(rx):  # where the rain landed is wet
            self._stamp_spots(rx, ry, ra)
        # Pearls (from the drops' tails) join as new drops, at rest, with new ids; one left on another
        # drop merges into it at once (no written frame holds overlapping drops).
        owners = np.repeat(np.arange(n), pearl_count)
        rows = np.concatenate([pearls[i, : pearl_count[i]] for i in range(n)]) if len(owners) else np.empty((0, 3))
        if len(rows):
            first_pearl = len(self.state)
            self._add(rows[:, 0], rows[:, 1], rows[:, 2], s.id[owners])
            if shot.physics.merging:
                self._merge_new(first_pearl)
        if self.obstacles:
            self._leave_obstacles_water()
        self.frame += 1
        return n * substeps

    def _trail_maps(self) -> tuple[np.ndarray, ...]:
        return (self.wetness, self.wetted)

    def _leave_obstacles_water(self) -> None:
        """The film the obstacles swept away, and the drops they leave: new, at rest (4.17)."""
        x, y, mass = self._obstacles_frame_end()
        if not len(x):
            return
        first = len(self.state)
        self._add(x, y, mass, np.full(len(x), -1, np.int64))
        new = self.state.select(np.arange(first, len(self.state)))
        self._obstacles_left(new.id, new.x, new.y, new.radius, new.mass)
        if self.shot.physics.merging:
            self._merge_new(first)

    def _condense(self, seconds: float) -> None:
        """Condensation (4.16): each live drop gains rho c pi a^2 per second (the vapour its
        footprint collects). A cap of rho V(1) a^3 kg then grows its contact radius at the constant
        speed c pi / (3 V(1)), so the frame's growth is taken exactly; booked as water in."""
        s = self.state
        speed = self.shot.rain.condensation * math.pi / (3.0 * float(cap_volume(1.0, self._theta)))
        grown = np.where(s.alive, s.radius + speed * seconds, s.radius)
        mass = np.where(s.alive, droplet_mass(grown, self._theta), s.mass)
        self.water_in += float(np.sum(mass - s.mass))
        s.radius[:] = grown
        s.mass[:] = mass

    def _rain_geometry(self) -> tuple[float, np.ndarray]:
        """(gain, toward): how many times the parked rate rain arrives at, and the unit direction it comes
        from. Parked it falls from the sky (gain 1, toward = up). A moving car meets it at
        v_rain - v_car (4.9): a curved surface catches |v_rain - v_car| / |v_rain| times the ground's rain
        from that direction, a plane its flux ratio (`airflow.plane_rain_gain`)."""
        g = np.asarray(self.shot.physics.gravity, dtype=np.float64)
        up = -g / np.linalg.norm(g) if np.linalg.norm(g) > 0 else np.array([0.0, 0.0, 1.0])
        if self.shot.vehicle.speed == 0:
            return 1.0, up
        rain = rain_velocity(self.shot)
        relative = rain - self._car
        toward = -relative / np.linalg.norm(relative)
        if self.kind.curved:
            return float(np.linalg.norm(relative) / np.linalg.norm(rain)), toward
        return plane_rain_gain(rain, self._car, surface_axes(self.shot)[2]), toward

    def _on_the_sky_side(self, rx, ry, ra, rt):
        """On a curved surface rain falls per m^2 of ground: each arrival drawn uniformly over the
        chart lands with the probability of its element's cosine to where the rain comes from (a
        thinned Poisson process, so rain.rate is per m^2 of the surface's shadow on the ground); a plane
        takes every arrival (rain.rate per m^2 of its own area)."""
        uv = np.stack([rx / self.width, ry / self.height], axis=-1)
        share = self.kind.sky_area_factor(uv, self._rain_from)
        if share is None:
            return rx, ry, ra, rt
        if not self.kind.developable:  # per chart area: times the true area of a chart metre squared
            j = self.kind.metric(uv)
            share = share * j[:, 0] * j[:, 2]
        keep = self._rain_rng.uniform(0.0, 1.0, len(rx)) < share
        return rx[keep], ry[keep], ra[keep], rt[keep]

    def _merge_new(self, first_new: int) -> None:
        """Merge overlaps after rows from `first_new` on joined; an absorbed new row (a pearl left on a
        drop) leaves no trace, any other absorbed drop is retired in this frame's table."""
        s = self.state
        before = s.alive.copy()
        self._merge(s)
        absorbed = before & ~s.alive
        if not absorbed.any():
            return
        s.fate[absorbed] = FATE_MERGED
        old = absorbed.copy()
        old[first_new:] = False
        self.retired = s.select(old) if self.retired is None else self.retired.append(s.select(old))
        self.state = s.select(~absorbed)

    def _add(self, x, y, mass, parent) -> None:
        """New drops at rest (pearls, rain, beads), with the next ids."""
        k = len(x)
        if not k:
            return
        x, y, mass = np.asarray(x, float), np.asarray(y, float), np.asarray(mass, float)
        zeros = np.zeros(k)
        new = PhysicalState(
            id=np.arange(self.next_id, self.next_id + k, dtype=np.int64), x=x, y=y, vx=zeros.copy(),
            vy=zeros.copy(), radius=contact_radius_from_mass(mass, self._theta), mass=mass, alive=np.ones(k, bool),
            stamp_x=x.copy(), stamp_y=y.copy(), fate=np.zeros(k, np.int8),
            **self._new_columns(np.asarray(parent, np.int64)),
        )
        self.next_id += k
        self.state = self.state.append(new)

    def drop_mass(self) -> float:
        """Water in the live drops, kg."""
        return float(np.sum(self.state.mass))

    def extra_columns(self, rows, x_axis, v_axis) -> dict[str, np.ndarray]:
        """Shape and lineage: elongation, heading (world) and parent of each drop."""
        return {
            "elongation": rows.elongation,
            "heading": rows.hx[:, None] * x_axis + rows.hy[:, None] * v_axis,
            "parent": rows.parent,
        }


SIMULATION = PhysicalSimulation
