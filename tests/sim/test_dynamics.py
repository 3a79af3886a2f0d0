"""The simulation stage against the physics it claims (model.md sections 2, 3, 5, 6).

Each test would fail if the physics were wrong: closed forms on flat surfaces, the resistance
threshold, steering into valleys, the speed controller, frame-rate independence, determinism.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.config import Shot, parse_shot
from pipeline.geometry import droplet_mass, surface_frame
from pipeline.sim.models.paper import Simulation, gram_schmidt_direction, reference_substep
from pipeline.sim.sampling import sample_normals
from pipeline.sim.surface import build_surface

G = 9.81


def make_shot(**sections: dict) -> Shot:
    return parse_shot(sections, "test")


def one_droplet(tilt: float, affinity: float, radius: float = 0.002, texture: str = "flat", **extra) -> Shot:
    """A single droplet in the middle of a 1 m surface, starting at rest."""
    return make_shot(
        shot={"frames": 24, "fps": 24, "substeps": 20, **extra.pop("shot", {})},
        surface={"texture": texture, "size": [1.0, 1.0], "tilt": tilt, "resolution": 64, **extra.pop("surface", {})},
        droplets={"count": 1, "radius": [radius, radius], "region": [[0.5, 0.5], [0.9, 0.9]]},
        physics={"affinity": affinity, **extra.pop("physics", {})},
        trail={"resolution": 64},
    )


def run(shot: Shot, frames: int | None = None) -> list[dict]:
    """Frame tables of a whole run, frame 1 (t = 0) first."""
    sim = Simulation(shot, build_surface(shot.surface))
    out = [sim.frame_arrays()]
    for _ in range((frames or shot.shot.frames) - 1):
        sim.step_frame()
        out.append(sim.frame_arrays())
    return out


# --- eq. 2, 5, 7 ---------------------------------------------------------------------------


def test_gram_schmidt_direction_is_orthogonal_to_the_normal():
    rng = np.random.default_rng(1)
    force = rng.normal(size=(500, 3))
    normal = rng.normal(size=(500, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    d = gram_schmidt_direction(force, normal)
    assert np.abs(np.sum(d * normal, axis=1)).max() < 1e-12
    # Nothing is lost that is not along N: d + (N . f) N == f.
    assert np.allclose(d + np.sum(normal * force, axis=1, keepdims=True) * normal, force)


def test_velocity_stays_in_the_surface_plane():
    shot = make_shot(
        shot={"frames": 12, "seed": 3},
        surface={"texture": "gravel", "tilt": 60, "bump_height": 0.004},
        droplets={"count": 50},
        physics={"affinity": 1e-5},
    )
    normal = np.asarray(surface_frame(60)[2])
    for table in run(shot):
        assert np.abs(table["velocity"] @ normal).max() < 1e-14
        assert np.abs(table["position"] @ normal).max() < 1e-14  # positions stay on the plane too


def test_net_push_sets_the_acceleration():
    """Speed after one substep from rest is (|d| - alpha) / m * dt, on a wall |d| = m g."""
    radius = 0.002
    mass = float(droplet_mass(radius, 70.0))
    alpha = 0.4 * mass * G
    shot = one_droplet(90, alpha, radius, shot={"substeps": 1}, physics={"max_speed": 10.0})
    sim = Simulation(shot, build_surface(shot.surface))
    sim.step_frame()
    speed = math.hypot(sim.state.vx[0], sim.state.vy[0])
    assert speed == pytest.approx((mass * G - alpha) / mass * shot.dt, rel=1e-12)
    assert sim.state.vy[0] < 0  # down the slope


# --- closed forms on flat surfaces ---------------------------------------------------------


def test_flat_wall_droplet_falls_straight_with_constant_acceleration_then_max_speed():
    radius, max_speed = 0.003, 0.3
    mass = float(droplet_mass(radius, 70.0))
    alpha = 0.5 * mass * G
    shot = one_droplet(90, alpha, radius, physics={"max_speed": max_speed})
    tables = run(shot)
    accel = G - alpha / mass
    t_cap = max_speed / accel
    v0 = 0.9
    for frame, table in enumerate(tables, start=1):
        t = (frame - 1) / shot.shot.fps
        u, v = table["uv"][0]
        assert u == 0.5  # not a hair of drift across the slope
        if t <= t_cap:
            fall = 0.5 * accel * t * t
        else:
            fall = 0.5 * accel * t_cap * t_cap + max_speed * (t - t_cap)
        # Semi-implicit Euler leads the exact curve by at most accel * dt * t (plus the cap step).
        tolerance = accel * shot.dt * t + max_speed * shot.dt + 1e-12
        assert abs((v0 - v) - fall) <= tolerance, (frame, v0 - v, fall)
    assert abs(np.linalg.norm(tables[-1]["velocity"][0]) - max_speed) < 1e-12


@pytest.mark.parametrize("tilt", [20.0, 45.0])
def test_resistance_threshold_on_a_tilted_plane(tilt):
    radius = 0.002
    mass = float(droplet_mass(radius, 70.0))
    push = mass * G * math.sin(math.radians(tilt))
    held = run(one_droplet(tilt, push * 1.001, radius))
    assert np.array_equal(held[-1]["uv"], held[0]["uv"])
    assert np.all(held[-1]["velocity"] == 0)
    moving = run(one_droplet(tilt, push * 0.999, radius))
    assert moving[-1]["uv"][0, 1] < moving[0]["uv"][0, 1] - 1e-6
    assert moving[-1]["uv"][0, 0] == 0.5


def test_resistance_never_reverses_a_droplet():
    """A moving droplet that reaches a zone it cannot be pushed through comes to rest, no bounce."""
    shot = make_shot(
        shot={"frames": 30, "seed": 2},
        surface={"texture": "gravel", "tilt": 30, "bump_height": 0.004},
        droplets={"count": 200, "radius": [0.001, 0.0025]},
        physics={"affinity": 3e-5},
    )
    tables = run(shot)
    g_down = -np.asarray(surface_frame(30)[1])  # down the slope
    for table in tables:
        assert np.all(table["velocity"] @ g_down >= -np.linalg.norm(table["velocity"], axis=1))
    # Some droplets stopped and stayed stopped: once at rest, always at rest on this field.
    first_still = np.linalg.norm(tables[10]["velocity"], axis=1) == 0
    ids = tables[10]["id"][first_still]
    assert len(ids) > 0
    final = {i: uv for i, uv in zip(tables[-1]["id"], tables[-1]["uv"])}
    then = {i: uv for i, uv in zip(tables[10]["id"], tables[10]["uv"])}
    assert all(np.array_equal(final[i], then[i]) for i in ids if i in final)


# --- steering by the bump map --------------------------------------------------------------


def sine_shot(tilt: float) -> Shot:
    return make_shot(
        shot={"frames": 48, "seed": 5, "substeps": 10},
        surface={"texture": "sine", "size": [0.3, 0.3], "tilt": tilt, "bump_height": 0.004, "sine_period": 0.03},
        droplets={"count": 60, "radius": [0.0015, 0.0025], "region": [[0.05, 0.95], [0.85, 0.95]]},
        physics={"affinity": 1e-5, "max_speed": 0.1, "bump_epsilon": 0.5, "bumpy_speed_factor": 1.0},
        trail={"resolution": 128},
    )


def distance_to_valley(u: np.ndarray, width: float, period: float) -> np.ndarray:
    """Metres from the nearest valley floor of the sine texture (height minimum at 3/4 period)."""
    phase = (u * width / period - 0.75) % 1.0
    return np.minimum(phase, 1.0 - phase) * period


def test_ridges_on_an_inclined_plane_channel_droplets_into_valleys():
    shot = sine_shot(45.0)
    tables = run(shot)
    width, period = shot.surface.size[0], shot.surface.sine_period
    start = distance_to_valley(tables[0]["uv"][:, 0], width, period)
    flank = (start > 0.1 * period) & (start < 0.4 * period)  # neither in a valley nor on a crest
    assert flank.sum() >= 20
    end_by_id = {i: uv for i, uv in zip(tables[-1]["id"], tables[-1]["uv"])}
    end = np.array([distance_to_valley(end_by_id[i][0], width, period) for i in tables[0]["id"][flank]])
    assert np.all(end < 0.05 * period), end.max() / period


def test_ridges_parallel_to_gravity_do_not_deflect_on_a_vertical_wall():
    """model.md section 3: on a wall gravity has no component along N for a ridge running down."""
    tables = run(sine_shot(90.0))
    by_id = {i: uv for i, uv in zip(tables[-1]["id"], tables[-1]["uv"])}
    for i, uv0 in zip(tables[0]["id"], tables[0]["uv"]):
        assert abs(by_id[i][0] - uv0[0]) < 1e-12


# --- speed controller (paper 3.3) ----------------------------------------------------------


def test_bumpy_areas_slow_droplets_and_speed_never_exceeds_max_speed():
    def speeds(epsilon: float) -> np.ndarray:
        shot = make_shot(
            shot={"frames": 20, "seed": 4},
            surface={"texture": "gravel", "tilt": 90, "bump_height": 0.003, "blur": 1.0},
            droplets={"count": 300},
            physics={"affinity": 1e-5, "max_speed": 0.1, "bump_epsilon": epsilon, "bumpy_speed_factor": 0.3},
        )
        tables = run(shot)
        return np.concatenate([np.linalg.norm(t["velocity"], axis=1) for t in tables[1:]])

    all_smooth = speeds(0.999)  # threshold never met: nothing counts as bumpy
    some_bumpy = speeds(0.01)
    assert all_smooth.max() <= 0.1 + 1e-12 and some_bumpy.max() <= 0.1 + 1e-12
    assert some_bumpy.mean() < 0.8 * all_smooth.mean()


def test_bumpy_speed_cap_is_max_speed_times_factor():
    shot = one_droplet(90, 0.0, texture="sine", surface={"bump_height": 0.004, "sine_period": 0.05},
                       physics={"max_speed": 0.2, "bump_epsilon": 0.0, "bumpy_speed_factor": 0.25})
    # bump_epsilon 0: every point off a crest or valley floor is bumpy.
    tables = run(shot)
    speed = np.linalg.norm(tables[-1]["velocity"][0])
    assert speed == pytest.approx(0.05, rel=1e-12)


# --- frame-rate independence, determinism, retirement --------------------------------------


def test_same_physical_step_gives_the_same_positions_at_24_and_48_fps():
    base = {"surface": {"texture": "brick", "tilt": 80}, "droplets": {"count": 40}, "physics": {"affinity": 1e-5}}
    at24 = run(make_shot(shot={"frames": 13, "fps": 24, "substeps": 20, "seed": 9}, **base))
    at48 = run(make_shot(shot={"frames": 25, "fps": 48, "substeps": 10, "seed": 9}, **base))
    for f24 in range(1, 14):
        a, b = at24[f24 - 1], at48[2 * f24 - 2]  # both at t = (f24 - 1) / 24
        assert np.array_equal(a["id"], b["id"])
        assert np.array_equal(a["uv"], b["uv"])


def test_24_and_48_fps_agree_within_integration_error_at_the_same_substeps():
    base = {"surface": {"texture": "flat", "tilt": 90}, "droplets": {"count": 10}, "physics": {"affinity": 1e-5}}
    at24 = run(make_shot(shot={"frames": 13, "fps": 24, "substeps": 10, "seed": 9}, **base))
    at48 = run(make_shot(shot={"frames": 25, "fps": 48, "substeps": 10, "seed": 9}, **base))
    a, b = at24[-1], at48[-1]
    assert np.abs(a["position"] - b["position"]).max() < 1e-3  # metres after 0.5 s


def test_fast_path_matches_the_numpy_reference():
    shot = make_shot(
        shot={"frames": 2, "substeps": 40, "seed": 1},
        surface={"texture": "brick", "tilt": 70, "bump_height": 0.003},
        droplets={"count": 300},
        physics={"affinity": 2e-5},
    )
    surface = build_surface(shot.surface)
    fast = Simulation(shot, surface)
    slow = Simulation(shot, surface)
    fast.step_frame()
    for _ in range(shot.shot.substeps):
        reference_substep(slow.state, slow.dynamics, surface.normals)
    s = slow.state.select(slow.state.alive)
    assert np.array_equal(fast.state.id, s.id)
    assert np.allclose(fast.state.x, s.x, rtol=0, atol=1e-12)
    assert np.allclose(fast.state.y, s.y, rtol=0, atol=1e-12)
    assert np.allclose(fast.state.vx, s.vx, rtol=0, atol=1e-12)


def test_droplets_leaving_the_surface_are_retired_not_wrapped():
    shot = make_shot(
        shot={"frames": 30, "seed": 1},
        surface={"texture": "flat", "size": [0.2, 0.2], "tilt": 90},
        droplets={"count": 20, "radius": [0.003, 0.004], "region": [[0.1, 0.9], [0.02, 0.3]]},
        physics={"affinity": 0.0, "max_speed": 0.2},
    )
    tables = run(shot)
    seen_dead: set[int] = set()
    for table in tables:
        assert not seen_dead & set(table["id"].tolist()), "a retired droplet came back"
        dead = ~table["alive"]
        assert np.all(table["uv"][dead, 1] < 0)  # reported where it left: below the bottom edge
        assert np.all((table["uv"][~dead] >= 0) & (table["uv"][~dead] <= 1))
        seen_dead |= set(table["id"][dead].tolist())
    assert len(seen_dead) == 20


# --- surface and trail ---------------------------------------------------------------------


def test_sine_normals_match_the_analytic_slope():
    shot = sine_shot(45.0)
    surface = build_surface(shot.surface)
    width, period, bump = shot.surface.size[0], shot.surface.sine_period, shot.surface.bump_height
    cols = surface.normals.shape[1]
    u = (np.arange(cols) + 0.5) / cols
    # Luminance 0.5 + 0.3 sin(2 pi x / P), so h = 0.3 bump sin(...) and dh/dx is its derivative.
    slope = 0.3 * bump * 2 * np.pi / period * np.cos(2 * np.pi * u * width / period)
    n = sample_normals(surface.normals, u, np.full(cols, 0.5))
    # Central differences of a sampled sine: relative error ~ (2 pi dx / P)^2 / 6.
    assert np.allclose(-n[:, 0] / n[:, 2], slope, atol=0.02 * np.abs(slope).max())
    assert np.abs(n[:, 1]).max() < 1e-6


def test_trail_has_no_gaps_and_the_contact_width():
    radius = 0.004
    shot = one_droplet(90, 0.0, radius, physics={"max_speed": 1.0}, shot={"frames": 6, "substeps": 2})
    shot = shot.with_overrides("trail", resolution=512)
    sim = Simulation(shot, build_surface(shot.surface))
    for _ in range(shot.shot.frames - 1):
        sim.step_frame()
    wet = sim.wetness
    rows, cols = wet.shape
    top = int((1 - 0.9) * rows) + 1
    bottom = int((1 - sim.state.y[0] / 1.0) * rows) - 1
    column = wet[top:bottom, cols // 2]
    assert column.min() > 0.99  # a droplet moving ~20 radii per substep leaves no gap
    middle = wet[(top + bottom) // 2]
    width_texels = middle.sum()
    assert width_texels == pytest.approx(2 * radius * cols, rel=0.05)
