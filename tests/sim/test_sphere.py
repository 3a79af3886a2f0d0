"""Drops on a sphere against closed forms (model.md 1, 4.15; docs/curved.md): the chart's metric and
frame turn are the sphere's own, a drop is held exactly while m g sin(phi) < F0 (phi from the top),
a free runner keeps to its great circle and comes out over a pole as itself, drops underneath let go
and the water books stay exact. Each would fail if the metric, the transport, the pole crossing or
the detachment were wrong or missing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.config import Shot, parse_shot
from pipeline.geometry import droplet_mass
from pipeline.sim.models.paper import Simulation as PaperSimulation
from pipeline.sim.models.physical import PhysicalSimulation, detach_hold
from pipeline.sim.surface import build_surface
from pipeline.surfaces import surface_kind
from pipeline.surfaces.base import SurfaceKind

G = 9.81
RADIUS = 0.05
SPEED = 1.0  # m/s: a runner goes more than once round before friction stops it
QUIET = {"model": "physical", "material": "glass", "wetting": False,
         "pearls": False, "merging": False, "trail_attraction": 0.0,
         "wet_retention": 0.0, "pinning_field": False}


def ball(physics=None, droplets=None, shot=None, rain=None, quiet=QUIET) -> Shot:
    return parse_shot(
        {
            "shot": {"frames": 24, "fps": 24, "substeps": 10, **(shot or {})},
            "surface": {"shape": "sphere", "radius": RADIUS, "texture": "flat", "resolution": 64},
            "droplets": {"count": 1, "radius": [0.003, 0.003], "contact_angle": 70, **(droplets or {})},
            "physics": {**quiet, **(physics or {})},
            "rain": rain or {},
            "trail": {"resolution": 256},
        },
        "test",
    )


def start(shot: Shot, uv, velocity=None, cls=PhysicalSimulation):
    """The shot's simulation with its drops at these surface coordinates (and velocities, m/s in
    their local frame; at rest without)."""
    sim = cls(shot, build_surface(shot.surface))
    s = sim.state
    uv = np.asarray(uv, dtype=np.float64)
    s.x[:] = uv[:, 0] * sim.width
    s.y[:] = uv[:, 1] * sim.height
    s.stamp_x[:] = s.x
    s.stamp_y[:] = s.y
    if velocity is not None:
        s.vx[:], s.vy[:] = np.asarray(velocity, dtype=np.float64).T
    return sim


def run(sim, frames: int) -> list[dict]:
    tables = [sim.frame_arrays()]
    for _ in range(frames - 1):
        sim.step_frame()
        tables.append(sim.frame_arrays())
    return tables


def retention(shot: Shot, a: float) -> float:
    """F0 = k gamma w (cos theta_r - cos theta_a), the uniform Furmidge retention (4.3)."""
    phys = shot.physics
    theta_a, theta_r = (math.radians(t) for t in phys.angles())
    return phys.retention_k * phys.surface_tension * 2 * a * (math.cos(theta_r) - math.cos(theta_a))


def test_the_sphere_chart_is_its_own_geometry():
    """Points at the radius, unit right-handed frames with N outward, dP = J (dx, dy) in the frame,
    the frame's turn the sphere's sin(lat) / R per chart metre east, the front facing the camera."""
    kind = surface_kind(ball().surface)
    assert kind.size == pytest.approx((2 * math.pi * RADIUS, math.pi * RADIUS))
    uv = np.random.default_rng(0).uniform([0, 0.05], [1, 0.95], (50, 2))
    p = kind.point(uv)
    x, v, n = kind.axes(uv)
    assert np.allclose(np.linalg.norm(p, axis=1), RADIUS) and np.allclose(n, p / RADIUS)
    assert np.allclose(np.cross(x, v), n) and np.allclose(np.sum(x * v, axis=1), 0)
    j = kind.metric(uv)
    h = 1e-6
    width, height = kind.size
    dpx = (kind.point(uv + [h, 0]) - kind.point(uv - [h, 0])) / (2 * h * width)
    dpy = (kind.point(uv + [0, h]) - kind.point(uv - [0, h])) / (2 * h * height)
    assert np.allclose(dpx, j[:, :1] * x, atol=1e-7)
    assert np.allclose(dpy, j[:, 1:2] * x + j[:, 2:] * v, atol=1e-7)
    lat = math.pi * (uv[:, 1] - 0.5)
    assert np.allclose(kind.connection(uv)[:, 0], np.sin(lat) / RADIUS)
    assert np.allclose(kind.connection(uv), SurfaceKind.connection(kind, uv), atol=1e-6)  # the generic one
    assert np.allclose(kind.curvature(uv), [1 / RADIUS, 0, 1 / RADIUS])
    assert np.allclose(kind.point([[0.3, 1.0]]), [[0, 0, RADIUS]])  # the north pole
    assert np.allclose(kind.axes([[0.5, 0.5]])[2], [[0, -1, 0]])  # the front faces the default camera


def test_the_sphere_is_drawn_closed_with_outward_faces():
    positions, normals, uv, faces = surface_kind(ball().surface).triangles()
    tri = positions[faces]
    area = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(np.sum(area * tri.mean(axis=1), axis=1) > 0)  # counter-clockwise seen from outside
    assert 0.5 * np.linalg.norm(area, axis=1).sum() == pytest.approx(4 * math.pi * RADIUS**2, rel=1e-3)


@pytest.mark.parametrize("margin", [0.97, 1.03])
def test_a_drop_on_a_sphere_is_held_exactly_while_m_g_sin_phi_is_below_f0(margin):
    shot = ball(droplets={"count": 3})
    a = 0.003
    m = float(droplet_mass(a, 70))
    phi = margin * math.asin(retention(shot, a) / (m * G))
    # Three drops at the same angle from the top, on three meridians (v = 1 - phi / pi).
    uv = [[0.5, 1 - phi / math.pi], [0.1, 1 - phi / math.pi], [0.8, 1 - phi / math.pi]]
    tables = run(start(shot, uv), 4)
    moved = np.linalg.norm(tables[-1]["uv"] - tables[0]["uv"], axis=1)
    if margin < 1:
        assert np.all(moved == 0.0), moved
    else:
        assert np.all(moved > 1e-4), moved
        # Each slides down its own meridian, away from the top.
        assert np.all(tables[-1]["uv"][:, 1] < 1 - phi / math.pi)
        assert np.allclose(tables[-1]["uv"][:, 0], tables[0]["uv"][:, 0], atol=1e-12)


def great_circle_deviation(positions: np.ndarray) -> tuple[float, float]:
    """(largest distance from the plane through the centre of the first two points, m; largest
    distance off the sphere, m) of a path of world points (k, 3)."""
    normal = np.cross(positions[0], positions[1])
    normal /= np.linalg.norm(normal)
    return float(np.max(np.abs(positions @ normal))), float(np.max(np.abs(np.linalg.norm(positions, axis=1) - RADIUS)))


def test_a_runner_without_pinning_keeps_to_its_great_circle_and_comes_out_over_a_pole_as_itself():
    """No gravity, no pinning: nothing but friction acts on a drop, so it slows along a geodesic. One
    starts on the equator heading 50 degrees north of east (its great circle reaches latitude 50),
    one runs up a meridian and over the north pole (it comes out at u + 1/2, going south)."""
    shot = ball(physics={"pinning": False, "gravity": [0, 0, 0], "detachment": False},
                droplets={"count": 2, "radius": [0.005, 0.005]})
    t = math.radians(50)
    sim = start(shot, [[0.3, 0.5], [0.5, 0.8]], [[SPEED * math.cos(t), SPEED * math.sin(t)], [0.0, SPEED]])
    tables = run(sim, 24)
    assert all(list(tb["id"]) == [0, 1] and tb["alive"].all() for tb in tables)
    path = np.stack([tb["position"] for tb in tables])  # (frames, 2, 3)
    for k in range(2):
        off_plane, off_sphere = great_circle_deviation(path[:, k])
        assert off_sphere < 1e-12
        assert off_plane < 5e-4 * RADIUS, off_plane  # measured 1.2e-4 R (6 um): the field's bilinear metric
    lat = np.degrees(np.arcsin(path[:, 0, 2] / RADIUS))
    assert lat.max() == pytest.approx(50, abs=0.5)  # over the top of its circle (frames 2 degrees apart)
    assert lat[-1] < 49  # and down the far side
    u = np.array([tb["uv"][1, 0] for tb in tables])
    v = np.array([tb["uv"][1, 1] for tb in tables])
    jump = np.flatnonzero(np.abs(np.diff(u)) > 0.25)
    # Over the north pole, the south one and the north again: u + 1/2 each time, v turning back.
    assert len(jump) == 3 and np.allclose(np.abs(np.diff(u)[jump]), 0.5), u
    after = v[jump + 1]
    assert after[0] > 0.9 and after[1] < 0.15 and after[2] > 0.9, v


def test_the_papers_model_carries_a_drop_over_a_pole_on_its_meridian():
    """No gravity: the resistance slows a drop evenly (it lasts m v0 / alpha); alpha at twice the pull
    of the bend, m v0^2 / R, keeps it on (4.15) for R / 4 of travel, past the pole 0.03 pi R away."""
    base = {"shot": {"frames": 12, "fps": 24, "substeps": 10},
            "surface": {"shape": "sphere", "radius": RADIUS, "texture": "flat", "resolution": 64},
            "droplets": {"count": 1, "radius": [0.0015, 0.0015]},
            "trail": {"resolution": 256}}
    v0 = 0.2
    m = float(droplet_mass(0.0015, 70))
    shot = parse_shot({**base, "physics": {"model": "jonsson-hast", "max_speed": 10.0, "gravity": [0, 0, 0],
                                           "affinity": 2 * m * v0**2 / RADIUS}}, "test")
    tables = run(start(shot, [[0.2, 0.97]], [[0.0, v0]], cls=PaperSimulation), 12)
    assert all(list(tb["id"]) == [0] and tb["alive"].all() for tb in tables)
    u = np.array([tb["uv"][0, 0] for tb in tables])
    assert np.allclose(u[-1], 0.7) and np.allclose(u[0], 0.2)
    path = np.stack([tb["position"][0] for tb in tables])
    assert great_circle_deviation(path)[0] < 1e-9
    assert path[-1, :2] @ path[0, :2] < 0  # it came to rest on the far side of the pole


def test_the_papers_model_keeps_a_runner_heading_north_east_on_its_great_circle_to_second_order():
    """No gravity: the resistance slows a drop along its path, so it follows a geodesic; heading 50
    degrees north of east from the equator, off its great circle's plane by what the step's rule
    leaves, which falls fourfold as the substeps double (the trapezoid rule, sampling.chart_move_between).
    A first-order step (J^-1 at the start only) is off by 4e-4 and 2e-4 R: it only halves."""
    t = math.radians(50)
    v0 = 0.3
    m = float(droplet_mass(0.0015, 70))
    off = []
    for substeps in (5, 10):
        shot = parse_shot({"shot": {"frames": 24, "fps": 24, "substeps": substeps},
                           "surface": {"shape": "sphere", "radius": RADIUS, "texture": "flat", "resolution": 64},
                           "droplets": {"count": 1, "radius": [0.0015, 0.0015]}, "trail": {"resolution": 256},
                           "physics": {"model": "jonsson-hast", "max_speed": 10.0, "gravity": [0, 0, 0],
                                       "affinity": 1.01 * m * v0**2 / RADIUS}}, "test")  # held: above m v^2 / R
        tables = run(start(shot, [[0.3, 0.5]], [[v0 * math.cos(t), v0 * math.sin(t)]], cls=PaperSimulation), 24)
        assert tables[-1]["alive"].all()
        path = np.stack([tb["position"][0] for tb in tables])
        assert np.degrees(np.arcsin(path[:, 2] / RADIUS)).max() > 20  # it ran well north
        off.append(great_circle_deviation(path)[0] / RADIUS)
    assert off[1] < 1e-5, off  # measured 2.0e-5 and 5.2e-6 R
    assert off[0] / off[1] > 3.0, off


def test_drops_under_a_sphere_let_go_above_the_size_their_contact_line_holds():
    """Two drops 10 degrees from the bottom: the one whose weight's pull off the surface,
    m g cos(10 deg), beats what its contact line holds, detach a, falls (fate 4); the other stays."""
    shot = ball(physics={"detachment": True}, droplets={"count": 2})
    hold = detach_hold(shot.physics, shot.physics.angles()[1])
    unit = float(droplet_mass(1.0, 70))
    g_n = G * math.cos(math.radians(10))
    a_c = math.sqrt(hold / (unit * g_n))  # m g_n = hold a
    sim = start(shot, [[0.3, 10 / 180], [0.7, 10 / 180]])
    s = sim.state
    s.radius[:] = [0.97 * a_c, 1.03 * a_c]
    s.mass[:] = droplet_mass(s.radius, 70)
    sim.water_in = float(np.sum(s.mass))
    sim.step_frame()
    table = sim.frame_arrays()
    assert list(table["id"][table["alive"]]) == [0]
    gone = ~table["alive"]
    assert list(table["id"][gone]) == [1] and list(table["fate"][gone]) == [4]
    assert sim.water_detached == pytest.approx(float(table["mass"][gone][0]), rel=1e-12)


def test_rain_on_a_ball_runs_round_collects_underneath_and_drips_with_exact_books():
    shot = ball(physics={"pinning_field": True, "merging": True, "wetting": True, "pearls": True,
                         "trail_attraction": 0.3},
                droplets={"count": 0}, rain={"rate": 3000.0, "radius": [0.002, 0.003]}, shot={"frames": 48})
    sim = PhysicalSimulation(shot, build_surface(shot.surface))
    fates, dripped_at = [], []
    for _ in range(47):
        sim.step_frame()
        t = sim.frame_arrays()
        gone = ~t["alive"]
        fates += list(t["fate"][gone])
        dripped_at += list(t["position"][gone & (t["fate"] == 4), 2])
    assert 4 in fates, "no drop dripped"
    # They let go underneath, the fast ones a little sooner (what following the bend takes, 4.15).
    assert np.mean(np.array(dripped_at) < 0) > 0.8 and max(dripped_at) < 0.1 * RADIUS, dripped_at
    total = sim.drop_mass() + sim.water_left + sim.water_gone + sim.water_detached
    assert total == pytest.approx(sim.water_in, rel=1e-12)
    assert sim.water_gone == 0.0  # a sphere has no edge to run off


def test_rain_falls_on_a_ball_by_its_shadow():
    """Arrivals drawn uniformly over the chart land with their element's true area times its
    sky-facing cosine: pi R^2 rate of them, all on the upper half."""
    shot = ball(rain={"rate": 100.0})
    sim = PhysicalSimulation(shot, build_surface(shot.surface))
    rng = np.random.default_rng(5)
    n = 200_000
    x, y = rng.uniform(0, sim.width, n), rng.uniform(0, sim.height, n)
    kept = sim._on_the_sky_side(x, y, np.ones(n), np.zeros(n))[1]
    assert np.all(kept >= 0.5 * sim.height)
    # Kept share = pi R^2 / (2 pi R x pi R) = 1 / (2 pi).
    assert len(kept) / n == pytest.approx(1 / (2 * math.pi), abs=3e-3)


def test_drops_and_beads_start_uniform_over_the_balls_true_area():
    """Half a sphere's area lies within 30 degrees of its equator (sin 30 = 1/2); a chart drawn
    uniformly would put a third there."""
    shot = ball(droplets={"count": 4000, "radius": [0.0005, 0.0005], "region": [[0, 1], [0, 1]]},
                rain={"beads": 4000})
    sim = PhysicalSimulation(shot, build_surface(shot.surface))
    lat = np.abs(np.pi * (sim.state.y / sim.height - 0.5))
    assert np.mean(lat < math.radians(30)) == pytest.approx(0.5, abs=0.03)


@pytest.mark.parametrize("seam", [False, True])
@pytest.mark.parametrize("margin", [0.97, 1.03])
def test_drops_at_latitude_60_merge_by_their_true_distance(margin, seam):
    """Two drops at latitude 60 side by side east-west, a true distance `margin` times the sum of their
    contact radii apart: they merge just under it, not just over, on the front and either side of the
    seam. In chart metres they read 1 / cos(60) = twice as far apart (and at that the spatial hash, in
    chart cells, would not even look)."""
    shot = ball(physics={"merging": True}, droplets={"count": 2})
    lat = math.radians(60)
    v = 0.5 + lat / math.pi
    sim = start(shot, [[0.5, v], [0.5, v]])
    s = sim.state
    a = float(s.radius[0])
    # Along the parallel, to first order: the great circle is 0.1 % shorter at this spacing.
    s.x[1] = s.x[0] + margin * 2 * a / math.cos(lat)
    if seam:  # the same spacing over u = 0, one drop farther from it than two radii in chart metres
        s.x[:] = [sim.width - 0.4 * margin * a / math.cos(lat), 1.6 * margin * a / math.cos(lat)]
    sim._merge(s)
    assert s.alive.tolist() == ([True, False] if margin < 1 else [True, True])


def test_a_runner_at_latitude_60_wets_its_true_width():
    """A drop run up a meridian through latitude 60: the ground its contact line wetted (the capsules
    of radius a, `wetted`) spans 2 a true metres across there, east-west, where a chart metre is
    cos(60) true metres (the chart's stamp would be half as wide)."""
    shot = ball(physics={"merging": False, "detachment": False}, shot={"frames": 2})
    sim = start(shot, [[0.5, 0.5 + 45 / 180]], [[0.0, SPEED]])
    sim.step_frame()
    assert sim.state.y[0] / sim.height > 0.5 + 64 / 180  # well past 60 degrees
    rows, cols = sim.wetted.shape
    tw = sim.width / cols
    r = int((1.0 - (0.5 + 60 / 180)) * rows)  # the texel row at latitude 60
    jxx = math.cos(math.pi * ((1.0 - (r + 0.5) / rows) - 0.5))
    across = int(np.sum(sim.wetted[r] > 0.5))
    a = float(sim.state.radius[0])
    assert across * tw * jxx == pytest.approx(2 * a, abs=1.5 * tw * jxx), (across, 2 * a / (tw * jxx))
    # The rendered film (swept tracks) is as wide as the footprint across the heading, no wider.
    film = int(np.sum(sim.wetness[r] > 0.0))
    assert film * tw * jxx <= 2 * a + 3 * tw * jxx
    assert film * tw * jxx > a


@pytest.mark.parametrize("margin", [0.9, 1.1])
def test_drops_either_side_of_a_pole_merge_by_their_true_distance(margin):
    """Two drops on opposite meridians near the north pole, `margin` times the sum of their contact
    radii apart over it: they merge under it, not over it. The chart's first-order distance (the metric
    at their midpoint) reads them pi / 2 too far apart, so without the pole's own pass they would not."""
    shot = ball(physics={"merging": True}, droplets={"count": 2})
    sim = start(shot, [[0.2, 0.9], [0.7, 0.9]], [[0.1, 0.0], [0.1, 0.0]])
    s = sim.state
    a = float(s.radius[0])
    s.y[:] = sim.height - margin * a  # each margin a from the pole along its meridian
    mass = float(np.sum(s.mass))
    sim._merge(s)
    assert s.alive.tolist() == ([True, False] if margin < 1 else [True, True])
    if margin < 1:  # the survivor at the pole, at rest: equal and opposite eastward momenta
        assert s.mass[0] == pytest.approx(mass, rel=1e-12)
        assert sim.height - s.y[0] < 1e-9 and abs(s.vx[0]) < 1e-9 and abs(s.vy[0]) < 1e-9


# --- true lengths on the ball: the pinning field, the contact line and the footprint (4.1, 4.13) ---

PIN_LENGTH = 0.001  # m: 157 correlation lengths round the equator, enough to measure one


def sphere_pinning(seed: int = 11):
    """The glass ball's contact-angle field as the simulation draws it (4.13), in degrees of theta_a."""
    from pipeline.sim.pinning import pinning_field

    kind = surface_kind(ball().surface)
    pf = pinning_field(kind.size, 60.0, 40.0, 5.0, PIN_LENGTH, seed, kind.point)
    return np.degrees(np.arccos(pf.cos_a)), kind


def lag_correlation(z: np.ndarray, rows: np.ndarray, d_row: int, d_col: int) -> float:
    """Correlation of z with itself d_row rows and d_col columns on (columns periodic: round the ball)."""
    a = z[rows]
    b = np.roll(z, -d_col, axis=1)[rows + d_row]
    return float(np.corrcoef(a.ravel(), b.ravel())[0, 1])


def test_the_pinning_field_on_a_sphere_has_its_correlation_length_both_ways_at_latitude_60():
    """At latitude 60 a correlation length east-west spans twice the chart metres it does at the
    equator (1 / cos(lat)); a field drawn on the chart's grid reads e^-4 there, not e^-1. Drawn over
    the ball's points it reads e^-1 both ways, as the plane's does at its length (within sampling)."""
    theta, kind = sphere_pinning()
    rows_n, cols = theta.shape
    lat = np.pi * (0.5 - (np.arange(rows_n) + 0.5) / rows_n)  # row 0 at the north pole
    band = np.flatnonzero(np.abs(np.degrees(lat) - 60.0) < 5.0)
    band = band[band + 8 < rows_n]
    meridian_texel = kind.size[1] / rows_n  # true metres per row
    parallel_texel = kind.size[0] / cols * math.cos(math.radians(60))  # true metres per column at 60
    ns = lag_correlation(theta, band, round(PIN_LENGTH / meridian_texel), 0)
    ew = lag_correlation(theta, band, 0, round(PIN_LENGTH / parallel_texel))
    assert abs(ns - math.exp(-1.0)) < 0.08
    assert abs(ew - math.exp(-1.0)) < 0.08
    assert abs(ew - ns) < 0.1
    # The plane's field at the same length, its correlation measured the same way.
    from pipeline.sim.pinning import pinning_field

    flat = pinning_field((0.15, 0.15), 60.0, 40.0, 5.0, PIN_LENGTH, 11)
    flat_theta = np.degrees(np.arccos(flat.cos_a))
    rows = np.arange(flat_theta.shape[0] - 8)
    plane = lag_correlation(flat_theta, rows, 0, round(PIN_LENGTH / (0.15 / flat_theta.shape[1])))
    assert abs(ew - plane) < 0.1
    # Its spread is the flat field's: 5 degrees about theta_a.
    assert abs(np.std(theta) - 5.0) < 0.5 and abs(np.mean(theta) - 60.0) < 0.5


def test_the_pinning_field_on_a_sphere_is_continuous_across_the_seam_and_over_a_pole():
    """Across the seam (the last column beside the first) the field steps as it does between any two
    neighbouring columns; round the circle of texels half a texel from a pole (a circle far smaller
    than a correlation length) it barely varies, and a point's value matches the one across the
    pole (u + 1/2), as the surface is one there. A field drawn on the chart's grid is independent
    texel to texel along that circle (a correlation length spans 4 texels of it at the equator)."""
    theta, _ = sphere_pinning()
    steps = np.abs(np.diff(theta, axis=1))
    seam = np.abs(theta[:, 0] - theta[:, -1])
    assert np.mean(seam) < 1.5 * np.mean(steps)
    half = theta.shape[1] // 2
    for row in (0, -1):
        ring = theta[row]
        # The ring's radius is L / 8: its values spread about sqrt(2) / 8 of the field's (its
        # gradient), independent ones as much as the field; across the pole as far as 2 / 8.
        assert np.std(ring) < 0.4 * np.std(theta)
        assert np.mean(np.abs(ring - np.roll(ring, half))) < 0.5 * np.std(theta)


def test_the_contact_line_on_a_sphere_at_latitude_60_reads_the_true_circle():
    """A drop at latitude 60 about to move east: its front, a true metres ahead, lies 2a chart
    metres east (j_xx = cos 60). Where theta_a changes 1.5a chart metres east of it, the front
    reads the other side's angle; a circle read in chart metres would stop at 0.75a true and read
    none of it."""
    from pipeline.sim.pinning import contact_line_force, contact_line_force_metric

    kind = surface_kind(ball().surface)
    width, height = kind.size
    a = 0.002
    py = height * (60.0 + 90.0) / 180.0
    jxx, jxy, jyy = kind.metric(np.array([[0.5, py / height]]))[0]
    assert abs(jxx - 0.5) < 1e-9 and jxy == 0.0 and jyy == 1.0
    cols = 4096
    x = (np.arange(cols) + 0.5) / cols * width
    px = 0.5 * width
    cos_r = np.full((64, cols), math.cos(math.radians(40.0)))
    cos_a = np.tile(np.where(x > px + 1.5 * a, math.cos(math.radians(80.0)), math.cos(math.radians(60.0))), (64, 1))
    uniform = math.cos(math.radians(40.0)) - math.cos(math.radians(60.0))
    chart, _ = contact_line_force(cos_a, cos_r, px, py, a, 1.0, 0.0, width, height, 32)
    true, _ = contact_line_force_metric(cos_a, cos_r, px, py, a, 1.0, 0.0, width, height, 32, jxx, jxy, jyy, True)
    assert chart == pytest.approx(uniform, abs=1e-12)
    assert true > uniform + 0.1  # the steeper advancing angle ahead holds it more


def test_the_footprint_on_a_sphere_at_latitude_60_covers_the_true_contact_circle():
    """The footprint's circle of radius a true metres, at latitude 60, reaches 2a chart metres east
    and west (1 / cos 60) and a north and south: normals that tilt beyond 1.5a chart metres east-west
    are under it, ones beyond 2.2a are not (nor, north-south, beyond 1.1a). Read in chart metres it
    would stop at a chart metres and see nothing tilt."""
    from pipeline.sim.fields import footprint_bumpiness, footprint_bumpiness_metric

    kind = surface_kind(ball().surface)
    width, height = kind.size
    a = 0.002
    u, v = 0.5, (60.0 + 90.0) / 180.0
    jxx, jxy, jyy = kind.metric(np.array([[u, v]]))[0]
    rows, cols = 2048, 4096
    x = ((np.arange(cols) + 0.5) / cols - u) * width
    y = ((1.0 - (np.arange(rows) + 0.5) / rows) - v) * height

    def tilted_beyond(ex: float, ny: float) -> np.ndarray:
        far = (np.abs(x)[None, :] > ex) | (np.abs(y)[:, None] > ny)
        normals = np.zeros((rows, cols, 3))
        normals[..., 2] = 1.0
        normals[far] = (0.6, 0.0, 0.8)
        return normals

    reaches = tilted_beyond(1.5 * a, 5.0 * a)
    assert footprint_bumpiness_metric(reaches, u, v, a, jxx, jxy, jyy, width, height, 16) > 0.05
    assert footprint_bumpiness(reaches, u, v, a / width, a / height, 16) == 0.0  # chart metres: short
    assert footprint_bumpiness_metric(tilted_beyond(2.2 * a, 1.1 * a), u, v, a, jxx, jxy, jyy, width, height,
                                      16) == 0.0
    assert footprint_bumpiness_metric(tilted_beyond(2.2 * a, 0.9 * a), u, v, a, jxx, jxy, jyy, width, height,
                                      16) > 0.05


def test_the_affinity_noise_on_a_sphere_has_its_correlation_both_ways_at_latitude_60():
    """The affinity noise (4.2), `affinity_correlation` texels of the bump map's mean size, drawn over
    the ball's points: at latitude 60 it falls to 1/e at twice that both east-west and north-south
    (on the chart's grid it would reach east-west only half as far)."""
    shot = ball(physics={"affinity_noise": 0.3, "affinity_correlation": 4.0})
    shot = shot.with_overrides("surface", resolution=1024)
    sim = PhysicalSimulation(shot, build_surface(shot.surface))
    z = sim.affinity
    rows_n, cols = z.shape
    assert abs(np.mean(z) - 1.0) < 1e-3 and abs(np.std(z) - 0.3) < 1e-3  # but where clipped at 0
    lat = np.pi * (0.5 - (np.arange(rows_n) + 0.5) / rows_n)
    band = np.flatnonzero(np.abs(np.degrees(lat) - 60.0) < 5.0)
    texel = math.sqrt(sim.width / cols * sim.height / rows_n)
    e_fold = 2.0 * 4.0 * texel  # exp(-r^2 / (4 s^2)) is 1/e at r = 2 s
    ns = lag_correlation(z, band, round(e_fold / (sim.height / rows_n)), 0)
    ew = lag_correlation(z, band, 0, round(e_fold / (sim.width / cols * 0.5)))
    assert abs(ns - math.exp(-1.0)) < 0.08 and abs(ew - math.exp(-1.0)) < 0.08, (ns, ew)
    assert abs(ew - ns) < 0.1  # on the chart grid: 0.29 and 0.03
