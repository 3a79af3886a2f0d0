"""Droplet merging (model.md 4.8, section 5) against what it claims: the survivor rule, mass and
momentum conservation, the cap radius of the merged mass, no overlap left, agreement with a
brute-force O(n^2) scan of the same order, and bit-for-bit reproducibility.
"""

from __future__ import annotations

import numba
import numpy as np
import pytest

from pipeline.geometry import WATER_DENSITY, contact_radius_from_mass, droplet_mass
from pipeline.sim.merging import merge_overlapping

ANGLE = 40.0
FIELDS = ("ids", "x", "y", "vx", "vy", "mass", "radius", "alive", "parent")


def make_drops(x, y, radius, vx=None, vy=None, angle=ANGLE):
    x = np.asarray(x, np.float64)
    n = x.shape[0]
    radius = np.asarray(radius, np.float64)
    return {
        "ids": np.arange(100, 100 + n, dtype=np.int64),
        "x": x.copy(),
        "y": np.asarray(y, np.float64).copy(),
        "vx": np.zeros(n) if vx is None else np.asarray(vx, np.float64).copy(),
        "vy": np.zeros(n) if vy is None else np.asarray(vy, np.float64).copy(),
        "mass": np.asarray(droplet_mass(radius, angle), np.float64),
        "radius": radius.copy(),
        "alive": np.ones(n, np.bool_),
        "parent": np.full(n, -1, np.int64),
    }


def copy(d):
    return {k: v.copy() for k, v in d.items()}


def run(d, angle=ANGLE):
    return merge_overlapping(*(d[k] for k in FIELDS), angle, WATER_DENSITY)


def random_drops(n, fill, seed, a_range=(0.5e-3, 2e-3)):
    """n drops uniform in a square sized so the discs cover `fill` of it (before overlap)."""
    rng = np.random.default_rng(seed)
    radius = rng.uniform(*a_range, n)
    side = np.sqrt(np.pi * np.sum(radius**2) / fill)
    x = rng.uniform(0.0, side, n)
    y = rng.uniform(0.0, side, n)
    vx = rng.normal(0.01, 0.05, n)
    vy = rng.normal(-0.2, 0.05, n)
    return make_drops(x, y, radius, vx, vy)


def brute_force(d, angle=ANGLE):
    """The same order, by an O(n^2) scan: each drop in index order merges with the lowest-index
    live drop it overlaps; the survivor repeats until it overlaps nobody."""
    d = copy(d)
    x, y, vx, vy, m, a, alive, parent = (d[k] for k in FIELDS[1:])
    merges = 0
    for i in range(len(x)):
        c = i
        while alive[c]:
            s = a + a[c]
            hit = alive & ((x - x[c]) ** 2 + (y - y[c]) ** 2 < s * s)
            hit[c] = False
            if not hit.any():
                break
            j = int(np.flatnonzero(hit)[0])
            sv, ab = (j, c) if (m[j] > m[c] or (m[j] == m[c] and j < c)) else (c, j)
            mt = m[sv] + m[ab]
            for arr in (x, y, vx, vy):
                arr[sv] = (m[sv] * arr[sv] + m[ab] * arr[ab]) / mt
            m[sv] = mt
            a[sv] = contact_radius_from_mass(mt, angle)
            alive[ab] = False
            parent[ab] = d["ids"][sv]
            merges += 1
            c = sv
    return d, merges


def overlapping_pairs(d):
    live = np.flatnonzero(d["alive"])
    x, y, a = d["x"][live], d["y"][live], d["radius"][live]
    dist2 = (x[:, None] - x[None, :]) ** 2 + (y[:, None] - y[None, :]) ** 2
    s = a[:, None] + a[None, :]
    hit = dist2 < s * s
    np.fill_diagonal(hit, False)
    return int(hit.sum()) // 2


def totals(d):
    live = d["alive"]
    m = d["mass"][live]
    return m.sum(), (m * d["vx"][live]).sum(), (m * d["vy"][live]).sum()


def test_two_overlapping_drops_merge_into_the_heavier():
    a0, a1 = 1.0e-3, 1.5e-3
    d = make_drops([0.010, 0.012], [0.020, 0.0205], [a0, a1], vx=[0.3, -0.1], vy=[-0.2, 0.05])
    before = copy(d)
    assert run(d) == 1
    m0, m1 = before["mass"]
    mt = m0 + m1
    assert d["alive"].tolist() == [False, True]
    assert d["parent"].tolist() == [101, -1]  # the absorbed points at the survivor; survivor's unchanged
    assert d["mass"][0] == before["mass"][0]  # the absorbed keeps its last mass
    assert d["mass"][1] == pytest.approx(mt, rel=1e-15)
    assert d["vx"][1] == pytest.approx((m0 * 0.3 + m1 * -0.1) / mt, rel=1e-14)
    assert d["vy"][1] == pytest.approx((m0 * -0.2 + m1 * 0.05) / mt, rel=1e-14)
    assert d["x"][1] == pytest.approx((m0 * 0.010 + m1 * 0.012) / mt, rel=1e-14)
    assert d["y"][1] == pytest.approx((m0 * 0.020 + m1 * 0.0205) / mt, rel=1e-14)
    assert d["radius"][1] == pytest.approx(contact_radius_from_mass(mt, ANGLE), rel=1e-14)
    assert droplet_mass(d["radius"][1], ANGLE) == pytest.approx(mt, rel=1e-13)


def test_heavier_first_survives_and_ties_go_to_the_lower_index():
    # Heavier first this time (the first test had it second); then an exact tie.
    d = make_drops([0.0, 0.002], [0.0, 0.0], [2e-3, 1e-3])
    assert run(d) == 1 and d["alive"].tolist() == [True, False] and d["parent"][1] == 100
    d = make_drops([0.0, 0.0015], [0.0, 0.0], [1e-3, 1e-3])
    assert run(d) == 1 and d["alive"].tolist() == [True, False] and d["parent"][1] == 100


@pytest.mark.parametrize("factor, merged", [(1.0 + 1e-9, 0), (1.0 - 1e-9, 1)])
def test_just_apart_drops_stay_apart(factor, merged):
    a0, a1 = 1.0e-3, 1.2e-3
    gap = (a0 + a1) * factor
    direction = np.array([0.6, 0.8])
    d = make_drops([0.3, 0.3 + gap * direction[0]], [0.7, 0.7 + gap * direction[1]], [a0, a1])
    before = copy(d)
    assert run(d) == merged
    if not merged:
        for k in FIELDS:
            np.testing.assert_array_equal(d[k], before[k])


def test_chain_is_followed_until_nothing_overlaps():
    # 0 and 1 touch; their merged drop, grown and moved, then reaches 2, which neither reached.
    a = 1e-3
    d = make_drops([0.0, 1.9e-3, 0.95e-3], [0.0, 0.0, 2.0e-3], [a, a, a])
    assert overlapping_pairs(d) == 1
    assert run(d) == 2
    assert d["alive"].tolist() == [True, False, False]
    assert d["parent"].tolist() == [-1, 100, 100]
    assert d["mass"][0] == pytest.approx(3 * droplet_mass(a, ANGLE), rel=1e-14)
    assert d["radius"][0] == pytest.approx(np.cbrt(3.0) * a, rel=1e-13)
    assert (d["x"][0], d["y"][0]) == pytest.approx((0.95e-3, 2.0e-3 / 3), rel=1e-13)


def test_dead_and_non_finite_drops_never_merge():
    d = make_drops([0.0, 0.001, 0.0005, 0.0007], [0.0, 0.0, 0.0, 0.0], [1e-3] * 4)
    d["alive"][1] = False
    d["x"][2] = np.nan
    d["radius"][3] = np.inf
    before = copy(d)
    assert run(d) == 0
    for k in FIELDS:
        np.testing.assert_array_equal(d[k], before[k])
    for n in (0, 1):
        e = make_drops(np.zeros(n), np.zeros(n), np.full(n, 1e-3))
        assert run(e) == 0


@pytest.fixture(scope="module")
def dense():
    return random_drops(2000, fill=0.5, seed=1234)


def test_dense_random_drops_conserve_and_leave_no_overlap(dense):
    d = copy(dense)
    assert overlapping_pairs(d) > 500
    m0, px0, py0 = totals(d)
    merges = run(d)
    assert merges > 500 and d["alive"].sum() == 2000 - merges
    # Chains happened: some survivor absorbed several, some absorbed drops had absorbed others.
    counts = np.bincount(d["parent"][~d["alive"]] - 100, minlength=2000)
    assert counts.max() >= 3
    assert np.any(~d["alive"] & (counts > 0))
    assert overlapping_pairs(d) == 0
    m1, px1, py1 = totals(d)
    assert m1 == pytest.approx(m0, rel=1e-12)
    assert px1 == pytest.approx(px0, rel=1e-12)
    assert py1 == pytest.approx(py0, rel=1e-12)
    live = d["alive"]
    np.testing.assert_allclose(d["radius"][live], contact_radius_from_mass(d["mass"][live], ANGLE), rtol=1e-13)
    # Every absorbed drop points at a drop of the set; following parents ends at a live one.
    dead = np.flatnonzero(~live)
    root = d["parent"][dead] - 100
    for _ in range(2000):
        step = ~d["alive"][root]
        if not step.any():
            break
        root[step] = d["parent"][root[step]] - 100
    assert d["alive"][root].all()


@pytest.mark.parametrize("fill, seed", [(0.5, 1234), (0.8, 7), (0.1, 99)])
def test_matches_brute_force_scan(fill, seed):
    d = random_drops(2000, fill=fill, seed=seed)
    ref, ref_merges = brute_force(d)
    got = copy(d)
    assert run(got) == ref_merges
    for k in ("ids", "alive", "parent"):
        np.testing.assert_array_equal(got[k], ref[k])
    # Floats: the same formulas, up to numba's fused multiply-adds and reciprocals.
    for k in ("x", "y", "vx", "vy", "mass", "radius"):
        np.testing.assert_allclose(got[k], ref[k], rtol=1e-13, atol=0.0)


def test_snowballing_drops_match_brute_force():
    # A few drops carry far more mass than their disc shows, so their first merge makes them huge:
    # past half a hash cell, past the whole table, and wide enough that the scan path is taken.
    d = random_drops(300, fill=0.3, seed=5)
    heavy = np.array([3, 50, 120, 200, 299])
    d["mass"][heavy] = droplet_mass(np.array([4e-3, 8e-3, 80e-3, 6e-3, 20e-3]), ANGLE)
    ref, ref_merges = brute_force(d)
    m0, px0, py0 = totals(d)
    got = copy(d)
    assert run(got) == ref_merges
    assert got["radius"][got["alive"]].max() > 40 * d["radius"].max()
    for k in ("alive", "parent"):
        np.testing.assert_array_equal(got[k], ref[k])
    for k in ("x", "y", "vx", "vy", "mass", "radius"):
        np.testing.assert_allclose(got[k], ref[k], rtol=1e-13, atol=0.0)
    assert overlapping_pairs(got) == 0
    assert totals(got) == pytest.approx((m0, px0, py0), rel=1e-12)


def test_a_drop_grown_past_the_table_is_still_found():
    # Drop 0 (its mass that of a 35 mm cap) absorbs 1 and spans more cells than the hash table
    # has; later 2 and 3 merge, and their survivor, grown, must find it.
    a = 1e-3
    x = [0.0, 1.5e-3, 38.9e-3, 37.0e-3] + [1.0 + 0.01 * k for k in range(100)]
    d = make_drops(x, np.r_[np.zeros(4), np.ones(100)], np.full(104, a))
    d["mass"][0] = droplet_mass(35e-3, ANGLE)
    d["mass"][3] = droplet_mass(3e-3, ANGLE)
    ref, ref_merges = brute_force(d)
    assert run(d) == ref_merges == 3
    assert d["alive"][:4].tolist() == [True, False, False, False]
    assert d["parent"][:4].tolist() == [-1, 100, 103, 100]
    np.testing.assert_allclose(d["x"], ref["x"], rtol=1e-13)


def test_same_input_same_output_at_any_thread_count(dense):
    first, second = copy(dense), copy(dense)
    assert run(first) == run(second)
    default = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        single = copy(dense)
        run(single)
    finally:
        numba.set_num_threads(default)
    for k in FIELDS:
        np.testing.assert_array_equal(first[k], second[k])
        np.testing.assert_array_equal(first[k], single[k])
