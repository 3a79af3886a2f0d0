"""`model = "physical"` against the physics it claims (model.md section 4): each test asserts a
behaviour and would fail if the mechanism were missing or wrong."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.config import Shot, parse_shot
from pipeline.geometry import contact_radius_from_mass, droplet_mass
from pipeline.sim.models.physical import PhysicalSimulation
from pipeline.sim.surface import build_surface

G = 9.81
# Every mechanism off but the one a test is about.
QUIET = {"model": "physical", "wetting": False, "pearls": False, "merging": False, "trail_attraction": 0.0,
         "pinning_field": False}  # the heterogeneous field off: the closed forms hold exactly


def shot_of(physics=None, droplets=None, surface=None, shot=None, rain=None, trail=None) -> Shot:
    return parse_shot(
        {
            "shot": {"frames": 48, "fps": 24, "substeps": 10, **(shot or {})},
            "surface": {"texture": "flat", "size": [1.0, 1.0], "tilt": 90, "resolution": 64, **(surface or {})},
            "droplets": {"count": 1, "radius": [0.002, 0.002], "region": [[0.5, 0.5], [0.9, 0.9]],
                         "contact_angle": 70, **(droplets or {})},
            "physics": {**QUIET, **(physics or {})},
            "rain": rain or {},
            "trail": {"resolution": 128, **(trail or {})},
        },
        "test",
    )


def simulate(shot: Shot, frames: int | None = None, setup=None) -> tuple[PhysicalSimulation, list[dict]]:
    sim = PhysicalSimulation(shot, build_surface(shot.surface))
    if setup is not None:
        setup(sim)
    tables = [sim.frame_arrays()]
    for _ in range((frames or shot.shot.frames) - 1):
        sim.step_frame()
        tables.append(sim.frame_arrays())
    return sim, tables


def retention(shot: Shot, a: float) -> float:
    phys = shot.physics
    theta_a, theta_r = (math.radians(t) for t in phys.angles())
    return phys.retention_k * phys.surface_tension * 2 * a * (math.cos(theta_r) - math.cos(theta_a))


# --- friction (4.3, 4.4) ------------------------------------------------------------------------


@pytest.mark.parametrize("tilt", [60.0, 90.0])
def test_a_drop_on_a_flat_incline_reaches_the_laws_terminal_speed(tilt):
    shot = shot_of(surface={"tilt": tilt, "size": [1.0, 4.0]}, droplets={"radius": [0.004, 0.004]})
    _, tables = simulate(shot)
    a = 0.004
    m = droplet_mass(a, 70)
    phys = shot.physics
    expected = (m * G * math.sin(math.radians(tilt)) - retention(shot, a)) / (
        phys.resolved("friction_beta") * 2 * a * phys.viscosity
    )
    speed = np.linalg.norm(tables[-1]["velocity"][0])
    assert expected > 0.05 and speed == pytest.approx(expected, rel=0.02)


def swing(u: np.ndarray) -> float:
    return float(u.max() - u.min())


def test_the_swing_across_a_groove_decays():
    """Released on a flank of the ridges of a 45-degree incline, a drop swings across its valley
    while it runs down; friction against the velocity damps the swing (the paper's resistance,
    along d^, cannot: model.md 4.4)."""
    shot = shot_of(
        physics={"material": "glass"},
        shot={"frames": 49},
        surface={"texture": "sine", "tilt": 45, "size": [0.2, 1.6], "resolution": 4096, "bump_height": 0.004,
                 "sine_period": 0.02},
        droplets={"radius": [0.003, 0.003], "region": [[0.5 + 0.004 / 0.2] * 2, [0.98, 0.98]]},
    )
    _, tables = simulate(shot)
    u = np.array([t["uv"][0, 0] for t in tables])
    assert tables[-1]["alive"][0]
    early, late = swing(u[:17]), swing(u[-16:])
    assert early > 0.0002 / 0.2 and late / early < 0.2, (early, late)


# --- pinning (4.3) -------------------------------------------------------------------------------


@pytest.mark.parametrize("material", ["glass", "paint", "stone"])
@pytest.mark.parametrize("tilt", [20.0, 90.0])
def test_the_critical_size_on_a_tilt_is_furmidges(material, tilt):
    shot = shot_of(physics={"material": material}, surface={"tilt": tilt})
    sin = math.sin(math.radians(tilt))
    # m(a) g sin = F0(a): m grows as a^3 and F0 as a, so the root is unique; bisect it.
    lo, hi = 1e-5, 0.05
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if droplet_mass(mid, 70) * G * sin > retention(shot, mid):
            hi = mid
        else:
            lo = mid
    critical = 0.5 * (lo + hi)
    for factor, moves in ((0.97, False), (1.03, True)):
        a = critical * factor
        s = shot_of(physics={"material": material}, surface={"tilt": tilt}, droplets={"radius": [a, a]},
                    shot={"frames": 12})
        _, tables = simulate(s)
        travelled = np.linalg.norm(tables[-1]["position"][0] - tables[0]["position"][0])
        assert (travelled > 1e-4) == moves, (material, tilt, factor, travelled)


# --- wetting (4.5) -------------------------------------------------------------------------------


def test_water_is_conserved_through_film_pearls_merging_and_rain():
    shot = shot_of(
        physics={"wetting": True, "pearls": True, "merging": True, "trail_attraction": 0.3,
                 "material": "glass", "film_thickness": 5e-6},
        droplets={"count": 60, "radius": [0.001, 0.004], "region": [[0.1, 0.9], [0.5, 0.95]]},
        surface={"texture": "brick", "size": [0.3, 0.3], "tilt": 80, "bump_height": 0.001},
        rain={"rate": 2000.0, "beads": 200},
        shot={"frames": 36},
    )
    sim, tables = simulate(shot)
    assert sim.water_left > 0 and sim.water_gone > 0
    assert any((t["parent"] >= 0).any() for t in tables)
    budget = sim.drop_mass() + sim.water_left + sim.water_gone
    assert abs(budget - sim.water_in) <= 1e-12 * sim.water_in


def test_a_wetting_drop_shrinks_and_stops_once_pinned():
    shot = shot_of(
        physics={"wetting": True, "film_thickness": 2e-5},
        surface={"size": [1.0, 4.0]},
        droplets={"radius": [0.005, 0.005]},
        shot={"frames": 145},
    )
    _, tables = simulate(shot)
    radius = np.array([t["radius"][0] for t in tables])
    speed = np.array([np.linalg.norm(t["velocity"][0]) for t in tables])
    assert radius[-1] < 0.8 * radius[0] and np.all(np.diff(radius) <= 0)
    assert speed.max() > 0.01 and np.all(speed[-12:] == 0.0)  # stopped, and stays stopped
    # It stopped because it had shrunk to the critical size: gravity no longer beats F0 (to the
    # crawl at which a contact line sticks, STOP_SPEED).
    assert droplet_mass(radius[-1], 70) * G < 1.01 * retention(shot, radius[-1])
    assert droplet_mass(radius[0], 70) * G > 2 * retention(shot, radius[0])


# --- pearls (4.6) --------------------------------------------------------------------------------


def test_fast_drops_shed_pearls_with_their_own_mass_and_slow_ones_do_not():
    fast = shot_of(physics={"pearls": True, "material": "glass"}, droplets={"radius": [0.004, 0.004]},
                   surface={"size": [1.0, 4.0]}, shot={"frames": 24})
    sim, tables = simulate(fast)
    last = tables[-1]
    pearls = last["parent"] == 0
    assert pearls.sum() >= 3
    assert np.all(np.linalg.norm(last["velocity"][pearls], axis=1) == 0.0)  # static
    parent = last["id"] == 0
    assert last["mass"][parent][0] + last["mass"][pearls].sum() == pytest.approx(tables[0]["mass"][0], rel=1e-12)
    # Below the critical capillary number: the same drop under a friction that keeps it slow.
    slow = shot_of(physics={"pearls": True, "material": "glass", "friction_beta": 1000.0},
                   droplets={"radius": [0.004, 0.004]}, surface={"size": [1.0, 4.0]}, shot={"frames": 24})
    _, tables = simulate(slow)
    speeds = [np.linalg.norm(t["velocity"][0]) for t in tables]
    assert max(speeds) > 0.01 and max(speeds) * 1e-3 / 0.072 < slow.physics.pearl_capillary
    assert not any((t["parent"] >= 0).any() for t in tables)


# --- trail attraction (4.7) --------------------------------------------------------------------


def test_a_drop_beside_an_earlier_trail_joins_it_far_more_often_than_on_dry_ground():
    def joined(attraction: float, wet: bool, seed: int) -> bool:
        rng = np.random.default_rng(seed)
        a = 0.002
        stripe = 0.5
        offset = 0.003 + a * rng.uniform(0.3, 0.9)  # centre beside the stripe's edge: the rim reaches in
        shot = shot_of(
            physics={"trail_attraction": attraction, "material": "glass"},
            surface={"texture": "brick", "bump_height": 0.0005, "size": [0.2, 1.0]},
            droplets={"radius": [a, a], "region": [[stripe + offset / 0.2] * 2, [0.9, 0.9]]},
            trail={"resolution": 400},
            shot={"frames": 24, "seed": seed},
        )

        def paint(sim):
            if wet:
                cols = sim.wetted.shape[1]
                lo, hi = int((stripe - 0.003 / 0.2) * cols), int((stripe + 0.003 / 0.2) * cols)
                sim.wetted[:, lo:hi] = 1.0  # the map the contact line reads (4.7)

        _, tables = simulate(shot, setup=paint)
        u = tables[-1]["uv"][0, 0]
        return abs(u - stripe) * 0.2 < 0.003  # inside the stripe

    seeds = range(12)
    with_trail = np.mean([joined(0.3, True, s) for s in seeds])
    dry = np.mean([joined(0.3, False, s) for s in seeds])
    print(f"joined an earlier trail: {with_trail:.0%}; on dry ground: {dry:.0%}")
    assert with_trail >= 0.75 and dry <= 0.25


# --- merging (4.8) -------------------------------------------------------------------------------


def test_merging_in_the_simulation_conserves_mass_and_momentum_and_keeps_ids():
    shot = shot_of(
        physics={"merging": True},
        droplets={"count": 300, "radius": [0.002, 0.005], "region": [[0.3, 0.7], [0.6, 0.9]]},
        shot={"frames": 2, "substeps": 1},
    )
    sim = PhysicalSimulation(shot, build_surface(shot.surface))
    # Drops placed onto each other merge before frame 1 is written; scatter the survivors again
    # so that they overlap during the step.
    s = sim.state
    rng = np.random.default_rng(2)
    s.x[:] = s.stamp_x[:] = rng.uniform(0.3, 0.7, len(s.x))
    s.y[:] = s.stamp_y[:] = rng.uniform(0.6, 0.9, len(s.y))
    before_mass = sim.drop_mass()
    sim.step_frame()
    table = sim.frame_arrays()
    merged = ~table["alive"] & (table["parent"] >= 0)
    assert merged.sum() > 10
    assert sim.drop_mass() + sim.water_gone == pytest.approx(before_mass, rel=1e-12)
    assert set(table["id"][table["alive"]]) <= set(range(300))
    assert len(set(table["id"].tolist())) == len(table["id"])
    del s


# --- emission (4.9) ------------------------------------------------------------------------------


def test_rain_arrives_at_its_rate_and_beads_move_only_once_merged():
    rate, side, seconds = 400.0, 0.2, 10.0
    shot = shot_of(
        physics={"merging": True, "pinning": True, "material": "glass"},
        droplets={"count": 0},
        surface={"size": [side, side]},
        rain={"rate": rate, "radius": [0.0002, 0.0004], "beads": 50, "bead_radius": [0.0003, 0.0005]},
        shot={"frames": int(seconds * 24) + 1, "fps": 24, "substeps": 2},
    )
    sim, tables = simulate(shot)
    arrived = sim.next_id - 50
    expected = rate * side * side * seconds
    assert abs(arrived - expected) / math.sqrt(expected) < 4
    # Small beads and raindrops are far below the critical size: nothing moved unless merged.
    for t in tables[1:]:
        moving = np.linalg.norm(t["velocity"], axis=1) > 0
        assert not moving.any()


# --- wind (4.10) ---------------------------------------------------------------------------------


def test_wind_deflects_a_drop_by_the_expected_force():
    a, wind = 0.003, 6.0
    shot = shot_of(physics={"pinning": False, "wind": [wind, 0.0, 0.0]}, droplets={"radius": [a, a]},
                   surface={"size": [2.0, 4.0]}, shot={"frames": 24})
    _, tables = simulate(shot)
    v = tables[-1]["velocity"][0]
    m = droplet_mass(a, 70)
    theta = math.radians(70)
    frontal = 2 * a * a * (1 - math.cos(theta)) / math.sin(theta)
    push = 0.5 * 1.2 * shot.physics.drag_coefficient * frontal * wind * wind
    assert v[0] > 0 and v[0] / -v[2] == pytest.approx(push / (m * G), rel=0.02)


# --- drying (4.11) -------------------------------------------------------------------------------


def test_the_trail_halves_its_wetness_in_tau_ln_2():
    tau = 0.5
    frames = 24 * tau * math.log(2)  # frames of 1/24 s in tau ln 2
    shot = shot_of(trail={"drying_time": tau}, droplets={"count": 0}, shot={"frames": 2})

    def wet(sim):
        sim.wetness[:] = 1.0

    sim, _ = simulate(shot, frames=1, setup=wet)
    for _ in range(round(frames)):
        sim.step_frame()
    assert float(sim.wetness.mean()) == pytest.approx(0.5 ** (round(frames) / frames), rel=1e-5)


# --- integration and determinism -----------------------------------------------------------------


def test_positions_at_10_substeps_are_within_a_quarter_radius_of_160():
    base = {"texture": "brick", "tilt": 75}
    tables = {}
    for substeps in (10, 160):
        shot = shot_of(
            # Merging and pearls off: they are events whose timing moves with dt, not integration error.
            physics={"wetting": True, "trail_attraction": 0.3},
            surface={**base, "size": [0.4, 0.4]},
            droplets={"count": 40, "radius": [0.0015, 0.004], "region": [[0.05, 0.95], [0.55, 0.95]]},
            shot={"frames": 12, "substeps": substeps},
        )
        tables[substeps] = simulate(shot)[1][-1]
    coarse, fine = tables[10], tables[160]
    common, i, j = np.intersect1d(coarse["id"], fine["id"], return_indices=True)
    assert len(common) >= 35
    gap = np.linalg.norm(coarse["position"][i] - fine["position"][j], axis=1) / fine["radius"][j]
    assert gap.max() < 0.25, gap.max()


def test_same_shot_and_seed_same_bytes_at_any_thread_count(tmp_path):
    import numba

    shot = shot_of(
        physics={"wetting": True, "pearls": True, "merging": True, "trail_attraction": 0.3, "affinity_noise": 0.3},
        droplets={"count": 200, "radius": [0.001, 0.004], "region": [[0.1, 0.9], [0.5, 0.95]]},
        surface={"texture": "brick", "size": [0.3, 0.3], "bump_height": 0.001},
        rain={"rate": 1000.0, "beads": 100},
        shot={"frames": 12},
    )
    runs = []
    for threads in (numba.config.NUMBA_NUM_THREADS, 1):
        numba.set_num_threads(threads)
        try:
            sim, tables = simulate(shot)
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        runs.append((b"".join(v.tobytes() for t in tables for v in t.values()), sim.wetness.tobytes()))
    assert runs[0] == runs[1]


def test_radius_follows_the_mass():
    m = droplet_mass(0.002, 70)
    assert contact_radius_from_mass(m, 70) == pytest.approx(0.002, rel=1e-12)


def test_beads_move_only_once_merged_past_retention():
    """Two beads, each just below the critical size on a glass wall, touch: the merged drop is
    above it and runs; a lone bead of the same size stays."""
    shot = shot_of(physics={"merging": True, "material": "glass"}, droplets={"count": 0},
                   rain={"beads": 3, "bead_radius": [0.002, 0.002]}, shot={"frames": 12},
                   surface={"size": [0.2, 0.4]})
    a = 0.0015  # below glass's critical radius at 70 degrees on a wall (1.77 mm); two merged: 1.89 mm

    def place(sim):
        s = sim.state
        s.x[:] = (0.05, 0.05 + 1.9 * a, 0.15)
        s.y[:] = 0.3
        s.stamp_x[:], s.stamp_y[:] = s.x, s.y
        s.mass[:] = droplet_mass(a, 70)
        s.radius[:] = a
        sim.water_in = sim.drop_mass()

    _, tables = simulate(shot, setup=place)
    first, last = tables[0], tables[-1]
    assert first["alive"].all() and np.all(np.linalg.norm(first["velocity"], axis=1) == 0)
    lone = last["id"] == 2
    assert np.linalg.norm(last["position"][lone][0] - first["position"][2]) == 0.0
    survivor = last["alive"] & (last["id"] != 2)
    assert survivor.sum() == 1 and last["mass"][survivor][0] == pytest.approx(2 * droplet_mass(a, 70), rel=1e-12)
    assert last["uv"][survivor][0, 1] < 0.3 / 0.4 - 0.05  # it ran


def test_an_affinity_map_image_sets_where_drops_are_held(tmp_path):
    """Left half black (no retention), right half white: identical drops run on the left only."""
    import imageio.v3 as iio

    from pipeline.config import load_shot

    image = np.zeros((32, 32, 3), np.uint8)
    image[:, 16:] = 255
    iio.imwrite(tmp_path / "affinity.png", image)
    (tmp_path / "s.toml").write_text(
        '[surface]\ntexture = "flat"\nsize = [0.2, 0.2]\n[droplets]\ncount = 20\nradius = [0.0015, 0.0015]\n'
        'region = [[0.05, 0.95], [0.7, 0.9]]\n[physics]\nmodel = "physical"\nmaterial = "glass"\n'
        'merging = false\npearls = false\nwetting = false\naffinity_map = "affinity.png"\n[shot]\nframes = 12\n'
    )
    shot = load_shot(tmp_path / "s.toml")
    _, tables = simulate(shot)
    first, last = tables[0], tables[-1]
    start = dict(zip(first["id"].tolist(), first["uv"].tolist()))
    now = dict(zip(last["id"].tolist(), last["uv"].tolist()))
    moved = {i: i not in now or np.linalg.norm(np.subtract(now[i], uv)) > 1e-4 for i, uv in start.items()}
    left = [moved[i] for i, uv in start.items() if uv[0] < 0.45]
    right = [moved[i] for i, uv in start.items() if uv[0] > 0.55]
    assert left and right and all(left) and not any(right)


def test_capillary_channelling_steers_drops_into_grooves_on_a_wall():
    """On a vertical wall ridges parallel to gravity do not deflect (model.md 3); the capillary
    term (4.12) pulls a drop on a flank down the height gradient into the groove."""
    def drift(k: float) -> float:
        shot = shot_of(
            physics={"channelling": k, "material": "glass"},
            surface={"texture": "sine", "size": [0.2, 1.0], "resolution": 2048, "bump_height": 0.004,
                     "sine_period": 0.02},
            droplets={"radius": [0.003, 0.003], "region": [[0.5 + 0.003 / 0.2] * 2, [0.9, 0.9]]},
            shot={"frames": 12},
        )
        _, tables = simulate(shot)
        return float(tables[-1]["uv"][0, 0] - tables[0]["uv"][0, 0]) * 0.2

    assert abs(drift(0.0)) < 1e-6
    moved = drift(2.0)
    assert abs(moved) > 5e-4


def test_a_sliding_drop_lengthens_along_its_heading():
    shot = shot_of(physics={"material": "glass"}, droplets={"radius": [0.004, 0.004]}, surface={"size": [1.0, 4.0]},
                   shot={"frames": 12})
    _, tables = simulate(shot)
    assert tables[0]["elongation"][0] == 1.0
    last = tables[-1]
    v = last["velocity"][0]
    assert last["elongation"][0] > 1.2
    np.testing.assert_allclose(last["heading"][0], v / np.linalg.norm(v), atol=1e-12)
    # Round at the same volume: the frame's radius is the cap of the drop's mass.
    assert droplet_mass(last["radius"][0], 70) == pytest.approx(last["mass"][0], rel=1e-12)


def test_the_render_draws_the_shrinking_drop_smaller():
    from pipeline.render.frame import frame_data

    shot = shot_of(physics={"wetting": True, "film_thickness": 2e-5}, surface={"size": [1.0, 4.0]},
                   droplets={"radius": [0.005, 0.005]}, shot={"frames": 49})
    sim, tables = simulate(shot)
    maps = build_surface(shot.surface).maps()
    spheres = [frame_data(shot, maps, t, sim.wetness).radii[0] for t in (tables[0], tables[-1])]
    assert spheres[1] < 0.9 * spheres[0]


@pytest.mark.slow
def test_a_fresh_compile_and_a_cache_load_give_the_same_bytes(tmp_path):
    """The first run of a fresh checkout compiles the numba kernels, every later run loads them from
    numba's cache: both must simulate the same bytes (with fused multiply-adds allowed they did not:
    the default shot's frame 6 differed in the last bit). Each run is its own process with its own
    cache folder: empty for the first, the one it filled for the second."""
    import os
    import subprocess
    import sys

    from pipeline.testing.checkout import scenes_dir

    shot = tmp_path / "default.toml"
    text = (scenes_dir() / "default.toml").read_text()
    shot.write_text(text.replace("frames = 48", "frames = 8", 1))
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    outputs = []
    for run in ("compiled", "cached"):
        out = tmp_path / run
        subprocess.run(
            [sys.executable, "-m", "pipeline", "simulate", str(shot), "--out", str(out)],
            env=env, check=True, capture_output=True,
        )
        outputs.append({p.name: p.read_bytes() for p in sorted((out / "sim").glob("droplets.*.npz"))})
    assert any((tmp_path / "numba").rglob("*.nbc")), "the first run wrote no numba cache"
    assert len(outputs[0]) == 8 and outputs[0] == outputs[1]
