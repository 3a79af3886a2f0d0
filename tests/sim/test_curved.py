"""Drops on a curved surface against closed forms (model.md 1, 4.15): a lying cylinder holds a drop
exactly while m g sin(phi) < F0, a runner without pinning keeps to its great circle and crosses the
seam as itself, the angle of a drop sliding round follows m dv/dt = m g sin(phi) - F0 - c v, a
ceiling keeps small drops and lets large ones go, and the water books stay exact with detachment.
Each would fail if the local frame, the wrap or the detachment were wrong or missing."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pipeline.config import Shot, parse_shot
from pipeline.geometry import droplet_mass
from pipeline.sim.models.paper import Simulation as PaperSimulation
from pipeline.sim.models.physical import PhysicalSimulation, detach_hold
from pipeline.sim.surface import build_surface
from pipeline.surfaces import surface_kind

G = 9.81
RADIUS = 0.02  # the cylinder's
QUIET = {"model": "physical", "material": "glass", "wetting": False,
         "pearls": False, "merging": False, "trail_attraction": 0.0,
         "wet_retention": 0.0, "pinning_field": False}


def rail(physics=None, droplets=None, surface=None, shot=None, rain=None) -> Shot:
    return parse_shot(
        {
            "shot": {"frames": 24, "fps": 24, "substeps": 10, **(shot or {})},
            "surface": {"shape": "cylinder", "radius": RADIUS, "length": 0.2, "tilt": 0, "texture": "flat",
                        "resolution": 64, **(surface or {})},
            "droplets": {"count": 1, "radius": [0.003, 0.003], "contact_angle": 70, **(droplets or {})},
            "physics": {**QUIET, **(physics or {})},
            "rain": rain or {},
            "trail": {"resolution": 256},
        },
        "test",
    )


def place(sim, uv) -> None:
    """Put the shot's drops at these surface coordinates, at rest."""
    s = sim.state
    uv = np.asarray(uv, dtype=np.float64)
    s.x[:] = uv[:, 0] * sim.width
    s.y[:] = uv[:, 1] * sim.height
    s.stamp_x[:] = s.x
    s.stamp_y[:] = s.y


def run(shot: Shot, uv, frames: int, cls=PhysicalSimulation):
    sim = cls(shot, build_surface(shot.surface))
    place(sim, uv)
    tables = [sim.frame_arrays()]
    for _ in range(frames - 1):
        sim.step_frame()
        tables.append(sim.frame_arrays())
    return sim, tables


def retention(shot: Shot, a: float) -> float:
    """F0 = k gamma w (cos theta_r - cos theta_a), the uniform Furmidge retention (4.3)."""
    phys = shot.physics
    theta_a, theta_r = (math.radians(t) for t in phys.angles())
    return phys.retention_k * phys.surface_tension * 2 * a * (math.cos(theta_r) - math.cos(theta_a))


def u_at(phi: float) -> float:
    """The u of the point phi radians from the top of the lying cylinder, towards the camera."""
    return (phi + math.pi / 2) / (2 * math.pi)


def phi_of(u) -> np.ndarray:
    return 2 * math.pi * np.asarray(u) - math.pi / 2


def test_the_cylinder_chart_is_its_own_geometry():
    """Points at the radius, unit right-handed frames with N outward, the top where the chart says."""
    kind = surface_kind(rail().surface)
    uv = np.random.default_rng(0).uniform(0, 1, (50, 2))
    p = kind.point(uv)
    x, v, n = kind.axes(uv)
    assert np.allclose(np.hypot(p[:, 1], p[:, 2]), RADIUS)
    assert np.allclose(np.cross(x, v), n) and np.allclose(np.linalg.norm(n, axis=1), 1)
    assert np.allclose(n, np.stack([0 * p[:, 0], p[:, 1], p[:, 2]], -1) / RADIUS)
    assert np.allclose(kind.point([[0.25, 0.5]]), [[0, 0, RADIUS]])  # the top
    assert np.allclose(kind.axes([[0.5, 0.5]])[2], [[0, -1, 0]])  # the front faces the default camera


@pytest.mark.parametrize("margin", [0.97, 1.03])
def test_a_drop_on_a_lying_cylinder_is_held_exactly_while_m_g_sin_phi_is_below_f0(margin):
    shot = rail(droplets={"count": 3})
    a = 0.003
    m = float(droplet_mass(a, 70))
    f0 = retention(shot, a)
    phi_c = math.asin(f0 / (m * G))
    # Three drops round the cylinder at the same angle from the top: front, back and further along.
    phi = margin * phi_c
    uv = [[u_at(phi), 0.3], [u_at(-phi), 0.5], [u_at(phi), 0.7]]
    _, tables = run(shot, uv, 4)
    moved = np.linalg.norm(tables[-1]["uv"] - tables[0]["uv"], axis=1)
    if margin < 1:
        assert np.all(moved == 0.0), moved
    else:
        assert np.all(moved > 1e-4), moved
        # Each slides away from the top, down its own side.
        assert np.all(np.abs(phi_of(tables[-1]["uv"][:, 0])) > phi)


def test_a_runner_without_pinning_keeps_to_its_great_circle_and_crosses_the_seam_as_itself():
    shot = rail(physics={"pinning": False}, droplets={"count": 2, "radius": [0.0015, 0.0015]})
    # One just off the top towards the front, one just off it towards the back (it runs over the seam).
    _, tables = run(shot, [[0.26, 0.35], [0.24, 0.65]], 24)
    last = tables[-1]
    assert list(last["id"]) == [0, 1] and last["alive"].all()
    for t in tables:
        assert np.array_equal(t["uv"][:, 1], tables[0]["uv"][:, 1])  # the axial coordinate never changes
        assert np.all((t["uv"][:, 0] >= 0) & (t["uv"][:, 0] < 1))
    crossed = [k for k in range(1, len(tables)) if tables[k]["uv"][1, 0] > tables[k - 1]["uv"][1, 0] + 0.5]
    assert crossed, "the back runner never crossed the seam"
    # The world position stays on the cylinder and in the plane of its circle.
    pos = np.stack([t["position"][1] for t in tables])
    assert np.allclose(np.hypot(pos[:, 1], pos[:, 2]), RADIUS) and np.allclose(pos[:, 0], pos[0, 0])


def test_the_trail_continues_across_the_seam():
    shot = rail(physics={"pinning": False}, droplets={"count": 1, "radius": [0.0015, 0.0015]})
    sim, tables = run(shot, [[0.24, 0.5]], 12)
    us = np.array([t["uv"][0, 0] for t in tables])
    assert us.max() > 0.9 and us.min() < 0.25  # it went over u = 0
    row = sim.wetness[sim.wetness.shape[0] // 2]
    assert row[0] > 0.5 and row[-1] > 0.5 and row[:3].min() > 0.5  # wet on both sides of the seam, no gap


def test_a_drop_on_the_seam_wets_both_sides_of_it():
    """An upright bottle holds a small drop at rest on u = 0: its wet spot lies on both edges of the map."""
    shot = rail(surface={"tilt": 90}, droplets={"count": 1, "radius": [0.0015, 0.0015]})
    sim = PhysicalSimulation(shot, build_surface(shot.surface))
    a = 0.0015
    place(sim, [[0.3 * a / sim.width, 0.5]])
    sim._stamp_spots(sim.state.x, sim.state.y, sim.state.radius)
    sim.step_frame()
    assert sim.frame_arrays()["alive"].all() and sim.state.vx[0] == 0.0  # held where it was put
    row = sim.wetness[sim.wetness.shape[0] // 2]
    assert row[0] > 0.5 and row[-1] > 0.5


@pytest.mark.parametrize("gap", [0.8, 1.2])
def test_drops_either_side_of_the_seam_merge_when_their_contact_discs_overlap(gap):
    a = 0.0012
    shot = rail(surface={"tilt": 90}, droplets={"count": 2, "radius": [a, a]}, physics={"merging": True})
    sim = PhysicalSimulation(shot, build_surface(shot.surface))
    # Centres `gap` times 2 a apart along the surface, one each side of u = 0.
    place(sim, [[gap * a / sim.width, 0.5], [1.0 - gap * a / sim.width, 0.5]])
    mass = float(np.sum(sim.state.mass))
    sim.step_frame()
    t = sim.frame_arrays()
    if gap < 1:
        assert t["alive"].sum() == 1 and list(t["fate"][~t["alive"]]) == [1]
        assert float(t["mass"][t["alive"]][0]) == pytest.approx(mass, rel=1e-12)
        u = t["uv"][t["alive"], 0][0]
        assert min(u, 1 - u) < 1e-9 or u < 2 * a / sim.width or u > 1 - 2 * a / sim.width  # at the seam
    else:
        assert t["alive"].sum() == 2
    books = sim.drop_mass() + sim.water_left + sim.water_gone + sim.water_detached
    assert books == pytest.approx(sim.water_in, rel=1e-12)


def test_the_angle_of_a_drop_sliding_round_a_lying_cylinder_follows_its_equation_of_motion():
    shot = rail(shot={"fps": 60, "substeps": 20})
    a = 0.003
    m = float(droplet_mass(a, 70))
    f0 = retention(shot, a)
    c = shot.physics.resolved("friction_beta") * 2 * a * shot.physics.viscosity
    phi0 = math.asin(min(1.0, 1.3 * f0 / (m * G)))
    _, tables = run(shot, [[u_at(phi0), 0.5]], 40)
    phi = np.array([phi_of(t["uv"][0, 0]) if t["alive"][:1].any() else np.nan for t in tables])
    times = np.arange(len(tables)) / shot.shot.fps

    def motion(_, y):  # y = (phi, v): m dv/dt = m g sin(phi) - F0 - c v, dphi/dt = v / R
        return [y[1] / RADIUS, G * math.sin(y[0]) - f0 / m - c * y[1] / m]

    exact = solve_ivp(motion, (0, times[-1]), [phi0, 0.0], t_eval=times, rtol=1e-10, atol=1e-12).y[0]
    reach = exact < math.radians(80)  # above the equator: no pull off the surface yet
    assert not np.isnan(phi[reach]).any() and phi[reach][-1] > phi0 + 0.5  # on the surface, and it really slid
    assert np.max(np.abs(phi[reach] - exact[reach])) < 2e-3, np.abs(phi - exact).max()


def test_a_ceiling_keeps_small_drops_and_lets_large_ones_go():
    phys = {"detachment": True}
    shot = parse_shot({"surface": {"texture": "flat", "size": [0.3, 0.3], "tilt": 180, "resolution": 64},
                       "droplets": {"count": 2, "radius": [0.002, 0.002], "contact_angle": 70},
                       "physics": {**QUIET, **phys}, "trail": {"resolution": 128}}, "test")
    hold = detach_hold(shot.physics, shot.physics.angles()[1])
    unit = float(droplet_mass(1.0, 70))  # m = unit a^3
    a_c = math.sqrt(hold / (unit * G))  # m g = hold a
    assert 10e-9 < unit / 1000 * a_c**3 < 500e-9  # water drips from a ceiling at tens to hundreds of uL

    def setup(sim):
        place(sim, [[0.3, 0.5], [0.7, 0.5]])
        s = sim.state
        s.radius[:] = [0.97 * a_c, 1.03 * a_c]
        s.mass[:] = droplet_mass(s.radius, 70)
        sim.water_in = float(np.sum(s.mass))

    sim = PhysicalSimulation(shot, build_surface(shot.surface))
    setup(sim)
    sim.step_frame()
    table = sim.frame_arrays()
    assert list(table["id"][table["alive"]]) == [0]
    gone = ~table["alive"]
    assert list(table["id"][gone]) == [1] and list(table["fate"][gone]) == [4]
    assert np.allclose(table["normal"], [0, 0, -1])
    assert sim.water_detached == pytest.approx(float(table["mass"][gone][0]), rel=1e-12)


def test_rain_on_a_rail_lands_on_its_sky_side_runs_round_and_drips_with_exact_books():
    shot = rail(physics={"pinning_field": True, "merging": True, "wetting": True, "pearls": True,
                         "trail_attraction": 0.3, "material": "glass"},
                droplets={"count": 0}, rain={"rate": 3000.0, "radius": [0.002, 0.003]}, shot={"frames": 48})
    sim = PhysicalSimulation(shot, build_surface(shot.surface))
    fates = []
    for _ in range(47):
        sim.step_frame()
        t = sim.frame_arrays()
        fates += list(t["fate"][~t["alive"]])
    assert 4 in fates, "no drop dripped"
    total = sim.drop_mass() + sim.water_left + sim.water_gone + sim.water_detached
    assert total == pytest.approx(sim.water_in, rel=1e-12)


def test_rain_falls_on_a_rail_by_its_sky_facing_area():
    """Arrivals drawn uniformly over the chart land with the cosine of their element: on a lying
    cylinder all on the upper half, and 1 / pi of them (the mean of max(0, sin phi) round it)."""
    shot = rail(rain={"rate": 100.0})
    sim = PhysicalSimulation(shot, build_surface(shot.surface))
    rng = np.random.default_rng(5)
    n = 200_000
    x, y = rng.uniform(0, sim.width, n), rng.uniform(0, sim.height, n)
    kept = sim._on_the_sky_side(x, y, np.ones(n), np.zeros(n))[0]
    normal_z = surface_kind(shot.surface).axes(np.stack([kept / sim.width, 0 * kept + 0.5], -1))[2][:, 2]
    assert np.all(normal_z >= 0)
    assert len(kept) / n == pytest.approx(1 / math.pi, abs=4e-3)


def test_the_papers_model_runs_round_a_rail_too():
    data = rail(droplets={"count": 2}).to_toml_dict()
    data = {**{k: v for k, v in data.items() if k not in ("rain", "vehicle")}, "physics": {"model": "jonsson-hast"},
            "trail": {k: v for k, v in data["trail"].items() if k != "drying_time"}}
    shot = parse_shot(data, "test")
    _, tables = run(shot, [[0.3, 0.4], [0.2, 0.6]], 12, cls=PaperSimulation)
    first, last = tables[0], tables[-1]
    seen = {int(i) for t in tables for i in t["id"]}
    assert seen == {0, 1}
    moved = np.abs(phi_of(last["uv"][last["alive"], 0]) - phi_of(first["uv"][last["alive"], 0]))
    assert len(moved) == 0 or np.all(moved > 0.05)
    assert np.array_equal(last["uv"][:, 1], first["uv"][:, 1][: len(last["uv"])])


def test_condensation_grows_a_bead_at_the_constant_speed_of_its_law_and_books_it():
    """da/dt = c pi / (3 V(1)) for a cap of V(1) a^3 collecting rho c pi a^2 (model.md 4.16)."""
    c = 5e-5
    shot = rail(surface={"tilt": 90}, droplets={"count": 1, "radius": [0.0005, 0.0005]},
                rain={"condensation": c}, shot={"frames": 24})
    sim, tables = run(shot, [[0.5, 0.5]], 24)
    a = np.array([t["radius"][0] for t in tables])
    assert np.all(np.diff(a) > 0) and tables[-1]["alive"].all()
    unit = float(droplet_mass(1.0, 70)) / 1000.0  # V(1)
    speed = c * math.pi / (3 * unit)
    assert np.diff(a) * shot.shot.fps == pytest.approx(np.full(len(a) - 1, speed), rel=1e-9)
    books = sim.drop_mass() + sim.water_left + sim.water_gone + sim.water_detached
    assert books == pytest.approx(sim.water_in, rel=1e-12)


def test_the_preview_cuts_a_track_where_it_crosses_the_seam():
    from pipeline.preview import _unwrapped

    track = [(0.1, 0.5), (0.02, 0.5), (0.97, 0.5), (0.9, 0.5)]
    assert _unwrapped(track) == [[(0.1, 0.5), (0.02, 0.5)], [(0.97, 0.5), (0.9, 0.5)]]
    assert _unwrapped(track[:2]) == [track[:2]] and _unwrapped([]) == []


def test_the_pinning_field_round_a_cylinder_runs_on_across_its_seam():
    """The cylinder is developable: its pinning field (4.13) stays smoothed white noise on the
    chart's grid, whose metres are true; the smoothing is periodic and the grid spans the chart
    exactly, so across the seam (the last column beside the first) it steps as between any two
    neighbouring columns, while a column half way round differs as an independent one."""
    from pipeline.sim.pinning import pinning_field

    shot = rail(physics={"pinning_field": True})
    sim = PhysicalSimulation(shot, build_surface(shot.surface))
    kind = surface_kind(shot.surface)
    assert kind.developable and kind.wraps_u
    field = pinning_field((sim.width, sim.height), 60.0, 40.0, 5.0, 0.002, 4)
    z = field.cos_a
    steps = np.mean(np.abs(np.diff(z, axis=1)))
    seam = np.mean(np.abs(z[:, 0] - z[:, -1]))
    assert seam < 1.5 * steps
    assert np.mean(np.abs(z[:, 0] - z[:, z.shape[1] // 2])) > 3.0 * steps
