"""The frame maps a renderer computes frame after frame (pipeline/render/frame.py): the trail maps
recomputed only where the wetness changed give the bytes of computing them whole."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import Shot
from pipeline.io.simframes import SurfaceMaps
from pipeline.render import frame as frame_module
from pipeline.render.frame import MAPS_BUFFERS, TrailMapsCache, resample_rows, resample_to, trail_maps
from pipeline.render.plugins import to_mitsuba_rows

# (wetness, albedo) sizes: upsampled (the default shot's 1024 -> 1536), odd, a block mean, the
# same, and one wetness texel spanning several tiles.
SHAPES = [
    ((96, 96), (144, 144)), ((100, 77), (130, 51)), ((64, 64), (32, 32)), ((50, 50), (50, 50)), ((8, 8), (300, 300)),
]


def shot_and_surface(source, shape, rng, dry_map: bool, wet_model: str = "film") -> tuple[Shot, SurfaceMaps]:
    trail = {"wet_darkening": 0.45, "wet_coat": 0.3, "wet_roughness": 0.05, "wet_model": wet_model}
    shot = Shot.model_validate({"trail": trail})
    albedo = rng.random((*shape, 3)).astype(np.float32)
    rough = rng.random(shape).astype(np.float32) if dry_map else None
    return shot, SurfaceMaps(albedo, np.full((*shape, 3), 0.5, np.float32), rough)


def strokes(source, rng, frames: int = 8):
    """Wetness maps of a growing trail: each frame adds a small wet patch somewhere (over 1 too)."""
    w = np.zeros(source, np.float32)
    for _ in range(frames):
        w = w.copy()
        r, c = rng.integers(0, source[0]), rng.integers(0, source[1])
        w[r : r + 3, c : c + 2] = 1.2 * rng.random()
        yield w


@pytest.mark.parametrize("wet_model", ["film", "porous"])
@pytest.mark.parametrize("dry_map", [False, True])
@pytest.mark.parametrize(("source", "shape"), SHAPES)
def test_the_cached_trail_maps_are_the_whole_computation_byte_for_byte(source, shape, dry_map, wet_model):
    rng = np.random.default_rng(4)
    shot, surface = shot_and_surface(source, shape, rng, dry_map, wet_model)
    cache = TrailMapsCache()
    maps = list(strokes(source, rng))
    for w in maps + maps[::-1]:  # any order of frames, going back included
        got = cache(shot, surface, w)
        for a, b in zip(got, trail_maps(shot, surface, w)):
            assert a.tobytes() == b.tobytes()
            assert np.shares_memory(to_mitsuba_rows(a), a)  # uploaded without a copy


def test_a_result_never_changes_while_held_and_dropped_ones_are_reused():
    rng = np.random.default_rng(5)
    shot, surface = shot_and_surface((96, 96), (144, 144), rng, False)
    cache = TrailMapsCache()
    maps = list(strokes((96, 96), rng, 6))
    held = [cache(shot, surface, w) for w in maps]  # every result kept alive
    for w, got in zip(maps, held):
        assert all(a.tobytes() == b.tobytes() for a, b in zip(got, trail_maps(shot, surface, w)))
    del held, got
    owners = set()
    for w in maps:  # one result at a time, as a renderer holds them: the kept buffers take turns
        got = cache(shot, surface, w)
        owners.add(id(got[1].base))
        assert got[1].tobytes() == trail_maps(shot, surface, w)[1].tobytes()
        del got
    assert len(owners) <= MAPS_BUFFERS  # patched in place, none made anew


def test_a_cache_that_misses_a_changed_tile_is_caught(monkeypatch):
    rng = np.random.default_rng(4)
    shot, surface = shot_and_surface((96, 96), (144, 144), rng, False)
    cache = TrailMapsCache()
    monkeypatch.setattr(frame_module, "_dirty_tiles", lambda changed, shape, tile=64: [])
    first, second = list(strokes((96, 96), rng, 2))
    cache(shot, surface, first)
    stale = cache(shot, surface, second)
    assert all(a.tobytes() != b.tobytes() for a, b in zip(stale, trail_maps(shot, surface, second)))


@pytest.mark.parametrize(("source", "shape"), SHAPES[:3])
def test_rows_and_columns_of_a_resample_alone_are_its_bytes(source, shape):
    w = np.random.default_rng(1).random(source).astype(np.float32)
    whole = resample_to(w, shape)
    rows = np.arange(3, shape[0] - 2)
    part = resample_rows(w, shape, rows, slice(5, shape[1] - 1))
    assert part.tobytes() == np.ascontiguousarray(whole[3 : shape[0] - 2, 5 : shape[1] - 1]).tobytes()
