"""The frame maps a renderer computes frame after frame (pipeline/render/frame.py): the wet base
colour recomputed only where the wetness changed gives the bytes of computing it whole."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.render import frame as frame_module
from pipeline.render.frame import WetBaseCache, resample_rows, resample_to, wet_base_color
from pipeline.render.plugins import to_mitsuba_rows

# (wetness, albedo) sizes: upsampled (the default shot's 1024 -> 1536), odd, a block mean, the
# same, and one wetness texel spanning several tiles.
SHAPES = [
    ((96, 96), (144, 144)), ((100, 77), (130, 51)), ((64, 64), (32, 32)), ((50, 50), (50, 50)), ((8, 8), (300, 300)),
]


def strokes(source, rng, frames: int = 8):
    """Wetness maps of a growing trail: each frame adds a small wet patch somewhere."""
    w = np.zeros(source, np.float32)
    for _ in range(frames):
        w = w.copy()
        r, c = rng.integers(0, source[0]), rng.integers(0, source[1])
        w[r : r + 3, c : c + 2] = rng.random()
        yield w


@pytest.mark.parametrize(("source", "shape"), SHAPES)
def test_the_cached_base_colour_is_the_whole_computation_byte_for_byte(source, shape):
    rng = np.random.default_rng(4)
    albedo = rng.random((*shape, 3)).astype(np.float32)
    cache = WetBaseCache()
    maps = list(strokes(source, rng))
    for w in maps + maps[::-1]:  # any order of frames, going back included
        got = cache(albedo, w, 0.45)
        assert got.tobytes() == wet_base_color(albedo, resample_to(w, shape), 0.45).tobytes()
        assert np.shares_memory(to_mitsuba_rows(got), got)  # uploaded without a copy


def test_a_cache_that_misses_a_changed_tile_is_caught(monkeypatch):
    rng = np.random.default_rng(4)
    albedo = rng.random((144, 144, 3)).astype(np.float32)
    cache = WetBaseCache()
    monkeypatch.setattr(frame_module, "_dirty_tiles", lambda changed, shape, tile=64: [])
    first, second = list(strokes((96, 96), rng, 2))
    cache(albedo, first, 0.45)
    stale = cache(albedo, second, 0.45)
    assert stale.tobytes() != wet_base_color(albedo, resample_to(second, (144, 144)), 0.45).tobytes()


@pytest.mark.parametrize(("source", "shape"), SHAPES[:3])
def test_rows_and_columns_of_a_resample_alone_are_its_bytes(source, shape):
    w = np.random.default_rng(1).random(source).astype(np.float32)
    whole = resample_to(w, shape)
    rows = np.arange(3, shape[0] - 2)
    part = resample_rows(w, shape, rows, slice(5, shape[1] - 1))
    assert part.tobytes() == np.ascontiguousarray(whole[3 : shape[0] - 2, 5 : shape[1] - 1]).tobytes()
