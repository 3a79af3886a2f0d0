"""Heterogeneous pinning in the physical model (model.md 4.13, 4.14) and rain landing on its substep
(4.9): what each mechanism changes, and that with the field off nothing does."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.config import Shot, parse_shot
from pipeline.geometry import droplet_mass
from pipeline.sim.models.physical import PhysicalSimulation
from pipeline.sim.surface import build_surface
from pipeline.stats import overlapping_pairs

QUIET = {"model": "physical", "wetting": False, "pearls": False, "merging": False, "trail_attraction": 0.0}


def shot_of(physics=None, droplets=None, surface=None, shot=None, rain=None) -> Shot:
    return parse_shot({
        "shot": {"frames": 24, "fps": 24, "substeps": 10, "seed": 4, **(shot or {})},
        "surface": {"texture": "flat", "size": [0.3, 0.6], "tilt": 90, "resolution": 32, **(surface or {})},
        "droplets": {"count": 1, "radius": [0.004, 0.004], "region": [[0.5, 0.5], [0.9, 0.9]],
                     "contact_angle": 35, **(droplets or {})},
        "physics": {**QUIET, "material": "glass", **(physics or {})},
        "rain": rain or {},
        "trail": {"resolution": 64},
    }, "test")


def run(shot: Shot, setup=None) -> tuple[PhysicalSimulation, list[dict]]:
    sim = PhysicalSimulation(shot, build_surface(shot.surface))
    if setup is not None:
        setup(sim)
    tables = [sim.frame_arrays()]
    for _ in range(shot.shot.frames - 1):
        sim.step_frame()
        tables.append(sim.frame_arrays())
    return sim, tables


def critical_radius(shot: Shot) -> float:
    """Contact radius at which gravity on a wall equals the uniform Furmidge retention (4.3)."""
    phys = shot.physics
    ta, tr = (math.radians(t) for t in phys.angles())
    k = phys.retention_k * phys.surface_tension * 2 * (math.cos(tr) - math.cos(ta))
    per_a3 = float(droplet_mass(1.0, shot.droplets.contact_angle)) * 9.81
    return math.sqrt(k / per_a3)


def _spread(sim: PhysicalSimulation, n: int, a: float) -> None:
    """n drops of contact radius a on a grid, well apart, at rest."""
    s = sim.state
    cols = 10
    x = 0.02 + 0.026 * (np.arange(n) % cols)
    y = 0.55 - 0.03 * (np.arange(n) // cols)
    s.x[:], s.y[:] = x, y
    s.stamp_x[:], s.stamp_y[:] = x, y
    s.radius[:] = a
    s.mass[:] = droplet_mass(np.full(n, a), sim._theta)


@pytest.mark.parametrize("field", [False, True])
def test_near_critical_drops_stick_or_break_free_where_the_field_lets_them(field):
    base = shot_of(droplets={"count": 40}, shot={"frames": 6})
    a = 0.97 * critical_radius(base)
    shot = shot_of(physics={"pinning_field": field}, droplets={"count": 40}, shot={"frames": 6})
    _, tables = run(shot, lambda sim: _spread(sim, 40, a))
    moved = np.linalg.norm(tables[-1]["uv"] - tables[0]["uv"], axis=1) > 1e-9
    if not field:
        assert not moved.any()  # uniform Furmidge: below critical, every drop is held
    else:
        assert 0 < moved.sum() < 40  # weak spots let some go, strong ones hold the rest


def test_a_big_drop_averages_the_field_a_small_one_feels_it():
    # The retention each drop feels relative to the uniform value, over many places: its scatter
    # falls with the contact radius (pinning.contact_line_force over a longer line).
    from pipeline.sim.pinning import contact_line_force, line_samples, pinning_field

    shot = shot_of()
    ta, tr = shot.physics.angles()
    length = shot.physics.resolved("pinning_length")
    f = pinning_field(tuple(shot.surface.size), ta, tr, shot.physics.resolved("pinning_spread"), length, 4)
    uniform = math.cos(math.radians(tr)) - math.cos(math.radians(ta))
    rng = np.random.default_rng(1)
    spread = {}
    for a in (0.2e-3, 4e-3, 8e-3):
        h = [contact_line_force(f.cos_a, f.cos_r, x, y, a, 0.0, -1.0, 0.3, 0.6, line_samples(a, length))[0]
             for x, y in zip(rng.uniform(0.02, 0.28, 400), rng.uniform(0.02, 0.58, 400))]
        spread[a] = float(np.std(h) / uniform)
    assert spread[0.2e-3] > 2.0 * spread[8e-3] > 0.05
    assert spread[4e-3] / spread[8e-3] == pytest.approx(math.sqrt(2.0), abs=0.25)  # 1 / sqrt(perimeter)


def test_a_runner_meanders_only_with_the_field():
    a = 0.004
    xs = {}
    for name, physics in (("off", {"pinning_field": False}), ("flat", {"pinning_spread": 0.0}), ("on", {})):
        _, tables = run(shot_of(physics=physics, droplets={"radius": [a, a]}, shot={"frames": 20}))
        x = np.array([t["uv"][0, 0] * 0.3 for t in tables if t["alive"][0]])
        assert len(x) > 8
        xs[name] = float(np.max(np.abs(x - x[0])))
    assert xs["off"] == 0.0 and xs["flat"] == 0.0  # straight down the fall line
    assert xs["on"] > 0.1 * a  # pulled sideways towards wettable ground


def test_pearls_pinch_off_at_defects_at_irregular_spacing():
    cv = {}
    for field in (False, True):
        shot = shot_of(physics={"pinning_field": field, "pearls": True}, droplets={"radius": [0.004, 0.004]},
                       surface={"size": [0.3, 2.0]}, shot={"frames": 24})
        _, tables = run(shot)
        seen, births = set(), []
        for t in tables:
            for i, p, uv, alive in zip(t["id"], t["parent"], t["uv"], t["alive"]):
                if i not in seen and p == 0 and alive:
                    births.append(uv * (0.3, 2.0))
                seen.add(int(i))
        assert len(births) >= 5
        gaps = np.linalg.norm(np.diff(np.array(births), axis=0), axis=1)
        cv[field] = float(np.std(gaps) / np.mean(gaps))
    assert cv[False] < 0.1 and cv[True] > 0.25


def test_rain_lands_on_its_substep_merges_there_and_no_frame_overlaps_and_water_is_kept():
    shot = shot_of(
        physics={"merging": True, "pearls": True, "wetting": True},
        droplets={"count": 6, "radius": [0.003, 0.0045], "region": [[0.1, 0.9], [0.6, 0.95]]},
        rain={"rate": 4000.0, "radius": [0.0006, 0.002], "beads": 600, "bead_radius": [0.0002, 0.0009]},
        shot={"frames": 16},
    )
    sim, tables = run(shot)
    size = np.array(shot.surface.size)
    seen, merged_on_landing = set(range(int(tables[0]["id"].max()) + 1)), 0
    for t in tables:
        live = t["alive"]
        assert overlapping_pairs(t["uv"][live] * size, t["radius"][live]) == 0
        for i, p, alive in zip(t["id"].tolist(), t["parent"].tolist(), live):
            if i not in seen and not alive and p >= 0:
                merged_on_landing += 1
            seen.add(i)
    assert merged_on_landing > 5  # written once, already absorbed: it merged in the substep it landed
    assert sim.drop_mass() + sim.water_left + sim.water_gone == pytest.approx(sim.water_in, rel=1e-12)
    again, tables2 = run(shot)
    for t1, t2 in zip(tables, tables2):
        for key in t1:
            np.testing.assert_array_equal(t1[key], t2[key])
