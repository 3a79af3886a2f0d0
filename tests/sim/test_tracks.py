"""Tracks as swept (model.md 6, physical model): the wetted track is as wide as the footprint across
the heading, thinner at its edges, ragged where the pinning field holds the receding line, and it
narrows as it dries. Each test fails if its mechanism is missing (mutations in the comments)."""

from __future__ import annotations

import math

import numpy as np

from pipeline.config import Shot, parse_shot
from pipeline.sim.models.physical import PhysicalSimulation
from pipeline.sim.pinning import pinning_field
from pipeline.sim.surface import build_surface
from pipeline.sim.tracks import EDGE_REACH, stamp_tracks

SIZE = (0.2, 0.4)
RES = 1024  # texels on the longer side: 0.39 mm


QUIET = {"model": "physical", "wetting": False, "pearls": False, "merging": False, "trail_attraction": 0.0,
         "pinning_field": False}


def shot_of(physics=None, droplets=None, surface=None, shot=None, trail=None) -> Shot:
    return parse_shot(
        {
            "shot": {"frames": 48, "fps": 24, "substeps": 10, **(shot or {})},
            "surface": {"texture": "flat", "size": [1.0, 1.0], "tilt": 90, "resolution": 64, **(surface or {})},
            "droplets": {"count": 1, "contact_angle": 70, **(droplets or {})},
            "physics": {**QUIET, **(physics or {})},
            "trail": {"resolution": 128, **(trail or {})},
        },
        "test",
    )


def simulate(shot: Shot):
    sim = PhysicalSimulation(shot, build_surface(shot.surface))
    tables = [sim.frame_arrays()]
    for _ in range(shot.shot.frames - 1):
        sim.step_frame()
        tables.append(sim.frame_arrays())
    return sim, tables


def runner(frames=8, trail=None, physics=None):
    """One 3 mm drop sliding straight down a flat wall (every other mechanism off)."""
    shot = shot_of(droplets={"radius": [0.003, 0.003], "region": [[0.5, 0.9], [0.5, 0.9]]},
                   surface={"size": list(SIZE)}, trail={"resolution": RES, **(trail or {})},
                   shot={"frames": frames}, physics=physics)
    return simulate(shot)


def row_widths(wetness, rows, texel):
    """Per map row, the wetted width (texels with any film) in metres."""
    return np.array([(wetness[r] > 0).sum() * texel for r in rows])


def track_rows(tables, height, shape):
    """Map rows the drop's path crossed, clear of its initial spot and of where it is now."""
    v0, v1 = tables[0]["uv"][0, 1], tables[-1]["uv"][0, 1]
    a = tables[0]["radius"][0]
    r0 = int((1.0 - v0) * shape[0] + 2 * a / height * shape[0])
    r1 = int((1.0 - v1) * shape[0] - 2 * a / height * shape[0])
    assert r1 - r0 > 20
    return range(r0, r1)


def test_the_track_is_as_wide_as_the_footprint_across_the_heading():
    # Mutation: emitting the contact radius a instead of a / sqrt(elongation) makes it 1.7 mm (4 texels) wider.
    sim, tables = runner()
    t = tables[-1]
    a, e = t["radius"][0], t["elongation"][0]
    assert e > 1.7  # an elongated runner
    texel = SIZE[1] / RES
    widths = row_widths(sim.wetness, track_rows(tables, SIZE[1], sim.wetness.shape), texel)
    footprint = 2 * a / math.sqrt(e)
    # The film reaches half a texel past the contact line on each side: 2 hw + 1 texel, within a texel.
    assert np.all(np.abs(widths - (footprint + texel)) <= texel), (widths / texel, footprint / texel)


def test_the_track_is_thinner_at_its_edges_than_at_its_centre():
    # Mutation: a flat stamp (film = 1 inside the edge) gives edges as thick as the centre.
    sim, tables = runner()
    rows = track_rows(tables, SIZE[1], sim.wetness.shape)
    for r in rows:
        wet = sim.wetness[r][sim.wetness[r] > 0]
        assert wet.max() > 0.95
        assert wet[0] < 0.7 and wet[-1] < 0.7
        centre = np.argmax(wet)
        assert np.all(np.diff(wet[: centre + 1]) >= 0) and np.all(np.diff(wet[centre:]) <= 0)


def straight_track(cos_r, mean, sd, reach, shape=(512, 256), size=(0.2, 0.4), half=0.002):
    """A vertical track of half width `half` down the middle of a map."""
    w = np.zeros(shape, np.float32)
    seg = np.array([[[0.1, 0.35, 0.1, 0.05, half]]])
    stamp_tracks(w, seg, np.array([1]), size[0], size[1], 2, cos_r, mean, sd, reach)
    return w


def test_edges_are_ragged_with_the_pinning_field_and_straight_without():
    # Mutation: ignoring the field in stamp_tracks (local = half) gives ruled edges with it on.
    pf = pinning_field((0.2, 0.4), 85.0, 60.0, 6.0, 0.0025, 7)
    mean, sd = float(pf.cos_r.mean()), float(pf.cos_r.std())
    rows = range(150, 380)
    texel = 0.5 * (0.2 / 256 + 0.4 / 512)
    ragged = row_widths(straight_track(pf.cos_r, mean, sd, EDGE_REACH), rows, 0.2 / 256)
    ruled = row_widths(straight_track(pf.cos_r, mean, sd, 0.0), rows, 0.2 / 256)
    assert np.ptp(ruled) == 0.0
    assert np.ptp(ragged) >= 3 * texel and np.std(ragged) > 0.5 * texel
    assert abs(np.mean(ragged) - ruled[0]) < 1.5 * texel  # ragged about the footprint, not wider on the whole
    # The same field pins every track the same way: the edge follows the field, not noise.
    again = row_widths(straight_track(pf.cos_r, mean, sd, EDGE_REACH), rows, 0.2 / 256)
    assert np.array_equal(ragged, again)


def test_a_runner_on_the_pinning_field_leaves_ragged_edges():
    # Mutation: PhysicalSimulation._stamp passing reach 0 with the field on: one width on every row.
    sim, tables = runner(frames=6, physics={"pinning_field": True, "material": "glass"})
    assert len(tables[-1]["uv"]) == 1 and tables[-1]["uv"][0, 1] < tables[0]["uv"][0, 1] - 0.02
    rows = track_rows(tables, SIZE[1], sim.wetness.shape)
    assert len(set(row_widths(sim.wetness, rows, 1.0).tolist())) >= 3


def test_a_drying_track_narrows_from_its_edges():
    # Mutation: a flat stamp (or no dry floor) keeps the dried track as wide as the fresh one.
    fresh, tables = runner(frames=8)
    dried, _ = runner(frames=8 + 24, trail={"drying_time": 0.5})
    rows = track_rows(tables, SIZE[1], fresh.wetness.shape)
    texel = SIZE[1] / RES
    w_fresh = row_widths(fresh.wetness, rows, texel)
    w_dried = row_widths(dried.wetness, rows, texel)
    assert np.all(w_dried <= w_fresh) and np.median(w_dried) <= np.median(w_fresh) - 2 * texel
    assert np.median(w_dried) > 0  # not gone: thinner, and narrower
