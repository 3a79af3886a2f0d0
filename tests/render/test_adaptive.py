"""Adaptive sampling (pipeline/render/adaptive.py, render.noise_threshold): the plan and the error
estimate without rendering, then tiny renders: byte-identical at any thread count and however the
frames are split, no recompiling, the header and the spp AOV, and no step between tiles that
stopped early and tiles that did not on a flat lit wall."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.config import parse_shot
from pipeline.io.images import read_exr, read_exr_header
from pipeline.render.adaptive import (
    TILE,
    PassSums,
    adaptive_plan,
    round_pass_size,
    round_passes,
    spp_histogram,
    tile_pixels,
    tiles_above,
)
from pipeline.testing.shots import tiny_shot

ROOT = Path(__file__).resolve().parents[2]
ADAPTIVE = ["--resolution", "48x32", "--spp", "128", "--noise-threshold", "0.05", "--min-spp", "32"]


# --- the plan and the estimate -------------------------------------------------------------------


def test_the_plan_rounds_to_whole_passes_and_doubles_each_round():
    plan = adaptive_plan("multijitter", 0.02, 32, 256)
    assert (plan.pass_spp, plan.min_spp, plan.max_spp) == (16, 32, 256)
    done, rounds = 0, []
    while done < plan.max_passes:
        k = round_passes(plan, done)
        rounds.append((k * plan.pass_spp, round_pass_size(plan, done, k)))
        done += k
    # 32, 64, 128, 256 spp in all; rounds of 64 and more in passes of 64 (one stratified set each)
    assert rounds == [(32, 16), (32, 16), (64, 64), (128, 64)]
    assert adaptive_plan("orthogonal", 0.02, 10, 20).pass_spp == 4  # orthogonal's only pass
    low = adaptive_plan("independent", 0.02, 1, 1)
    assert (low.min_spp, low.max_spp) == (32, 32)  # two passes at least: a spread to estimate from
    odd = adaptive_plan("independent", 0.02, 40, 100)
    assert (odd.min_spp, odd.max_spp) == (48, 112)


def test_the_error_is_the_standard_error_of_the_mean_relative_to_sqrt_luminance():
    rng = np.random.default_rng(1)
    sums = PassSums.empty(16, 16, 4)
    grey, sigma = 0.25, 0.05  # pass means of a grey pixel with this spread
    pixels = np.arange(256)
    for _ in range(8):
        means = grey + sigma * rng.standard_normal((256, 1, 1)) * np.ones((1, 1, 4))
        sums.add(pixels, means.astype(np.float32), 16)
    assert (sums.passes == 8).all() and (sums.samples == 128).all()
    expected = sigma / np.sqrt(8) / np.sqrt(grey)
    np.testing.assert_allclose(np.median(sums.error()), expected, rtol=0.15)
    np.testing.assert_allclose(sums.mean()[..., 0].mean(), grey, atol=3 * sigma / np.sqrt(8 * 256))


def test_the_variance_is_that_of_each_pixels_mean_luminance():
    rng = np.random.default_rng(2)
    sums = PassSums.empty(8, 8, 4)
    sigma = 0.04
    for _ in range(32):
        means = 0.3 + sigma * rng.standard_normal((64, 1, 1)) * np.ones((1, 1, 4))
        sums.add(np.arange(64), means.astype(np.float32), 16)
    # Pass means of spread sigma in every channel: luminance spread sigma too (the weights sum to 1).
    np.testing.assert_allclose(np.median(sums.variance()), sigma**2 / 32, rtol=0.2)
    assert sums.variance().shape == (8, 8)


def test_tiles_above_the_threshold_and_their_pixels():
    error = np.zeros((20, 20))
    error[3, 17] = 1.0  # one noisy pixel in the tile at (0, 2) of a 3 x 3 grid (edges cut)
    tiles = tiles_above(error, 0.5)
    assert tiles.shape == (3, 3) and tiles.sum() == 1 and tiles[0, 2]
    pixels = tile_pixels(tiles, 20, 20)
    assert len(pixels) == TILE * (20 - 2 * TILE)  # the cut tile: 8 rows x 4 columns
    assert (np.diff(pixels.astype(np.int64)) > 0).all()
    assert spp_histogram(np.array([[64, 32], [32, 32]])) == "32:3,64:1"


def test_the_render_key_covers_the_threshold_only_when_it_is_on():
    base = parse_shot({"shot": {"name": "k"}})
    assert base.render_key("s") == base.with_overrides("render", min_spp=64).render_key("s")
    on = base.with_overrides("render", noise_threshold=0.02)
    assert len({base.render_key("s"), on.render_key("s"), on.with_overrides("render", min_spp=64).render_key("s"),
                on.with_overrides("render", noise_threshold=0.03).render_key("s")}) == 4


# --- rendering -----------------------------------------------------------------------------------


def adaptive_renderer(tmp_path: Path, variant: str, **render_keys):
    from pipeline.config import load_shot
    from pipeline.io.simframes import ShotPaths
    from pipeline.render.loop import ShotRenderer

    shot_file = tmp_path / "tiny.toml"
    shot_file.write_text(tiny_shot(frames=3, aovs=True))
    sim = tmp_path / "sim"
    assert main(["simulate", str(shot_file), "--out", str(sim)]) == 0
    keys = {"resolution": (48, 32), "spp": 128, "noise_threshold": 0.05, "min_spp": 32, **render_keys}
    shot = load_shot(shot_file).with_overrides("render", **keys)
    return ShotRenderer(shot, ShotPaths(sim), [2], variant)


def test_an_adaptive_frame_is_the_same_bytes_on_one_thread_and_reuses_its_kernels(tmp_path, render_variant):
    import drjit as dr

    if not render_variant.startswith("llvm"):
        pytest.skip("adaptive sampling and drjit's thread count are the JIT variants'")
    renderer = adaptive_renderer(tmp_path, render_variant)
    first = renderer.render_frame(2)
    spp = renderer.spp_map.copy()
    assert first.shape == (32, 48, 11) and np.isfinite(first).all()
    assert len(np.unique(spp)) > 1 and spp.min() == 32 and spp.max() <= 128  # samples went somewhere
    threads = dr.thread_count()
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        again = renderer.render_frame(2)
        renderer.render_frame(3)  # another frame: the same kernels, other rounds and pixels
        launched = dr.kernel_history([dr.KernelType.JIT])
        assert launched and all(k["cache_hit"] and not k["cache_disk"] for k in launched)
        dr.set_thread_count(1)
        one = renderer.render_frame(2)
    finally:
        dr.set_thread_count(threads)
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    assert first.tobytes() == again.tobytes() == one.tobytes()
    assert (renderer.spp_map == spp).all()


def flat_wall_renderer(tmp_path: Path, variant: str, **render_keys):
    """A flat, evenly coloured wall, no drops, under the default studio light (a gradient)."""
    from pipeline.io.simframes import ShotPaths, write_droplets, write_surface_maps, write_trail
    from pipeline.render.loop import ShotRenderer
    from pipeline.sim.surface import build_surface
    from pipeline.testing.refcases import place_droplets

    shot = parse_shot({
        "shot": {"name": "wall", "frames": 1, "seed": 1},
        "surface": {"texture": "flat", "size": [0.2, 0.2], "tilt": 90},
        "trail": {"resolution": 32},
        "camera": {"framing": "fill"},
        "render": {"resolution": [64, 48], **render_keys},
    })
    paths = ShotPaths(tmp_path)
    write_surface_maps(paths, build_surface(shot.surface).maps())
    table = place_droplets(shot, np.array([[0.5, 0.5]]), np.array([0.003]))
    table["alive"] = np.zeros(1, bool)
    write_droplets(paths.droplets(1), **table)
    write_trail(paths.trail(1), np.zeros((32, 32), np.float32))
    return ShotRenderer(shot, paths, [1], variant)


def tile_steps(residual: np.ndarray, spp: np.ndarray) -> np.ndarray:
    """z-scores of the step in mean residual between each pair of neighbouring tiles that got
    different spp (the tile means' noise from the spread of their pixels)."""
    th, tw = residual.shape[0] // TILE, residual.shape[1] // TILE
    tiles = residual.reshape(th, TILE, tw, TILE).transpose(0, 2, 1, 3).reshape(th, tw, -1)
    mean, se = tiles.mean(-1), tiles.std(-1, ddof=1) / np.sqrt(TILE * TILE)
    tile_spp = spp[::TILE, ::TILE]
    z = []
    for (a, b) in (((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                   ((slice(1, None), slice(None)), (slice(None, -1), slice(None)))):
        differ = tile_spp[a] != tile_spp[b]
        z.append(np.abs(mean[a] - mean[b])[differ] / np.hypot(se[a], se[b])[differ])
    return np.concatenate(z)


def test_a_flat_lit_wall_has_no_step_between_tiles_that_stopped_early_and_those_that_did_not(
    tmp_path, render_variant
):
    if not render_variant.startswith("llvm"):
        pytest.skip("adaptive sampling needs a JIT variant")
    reference = flat_wall_renderer(tmp_path / "ref", render_variant, spp=1024).render_frame(1)
    renderer = flat_wall_renderer(tmp_path / "ad", render_variant, spp=256, noise_threshold=0.006, min_spp=32)
    image = renderer.render_frame(1)
    spp = renderer.spp_map
    luminance = np.array([0.2126, 0.7152, 0.0722])
    residual = (image[..., :3] - reference[..., :3]).astype(np.float64) @ luminance
    z = tile_steps(residual, spp)
    # Tiles stopped at different rounds, and enough pairs of them meet to see a step.
    assert len(np.unique(spp)) >= 2 and len(z) >= 10, (np.unique(spp, return_counts=True), len(z))
    # No pair steps beyond 4.5 sigma (of about 40 pairs, a false alarm once in ~10^4 runs).
    assert z.max() < 4.5, z.max()
    # ... and the tiles of each spp are, in their mean, the reference's (no darker early stoppers).
    for count in np.unique(spp):
        d = residual[spp == count]
        assert abs(d.mean()) < 4.5 * d.std() / np.sqrt(d.size), (count, d.mean())
    # The same check sees a 3% step put into the tiles that stopped first.
    stepped = np.where(spp == spp.min(), residual + 0.03 * (image[..., :3] @ luminance), residual)
    assert tile_steps(stepped, spp).max() > 4.5


def test_an_adaptive_render_writes_the_spp_aov_and_the_header_and_any_split_is_the_same_bytes(
    tmp_path, render_variant
):
    if not render_variant.startswith("llvm"):
        pytest.skip("adaptive sampling needs a JIT variant")
    shot = tmp_path / "tiny.toml"
    shot.write_text(tiny_shot(frames=3, aovs=True))
    for run, frames in (("all", "1-3"), ("one", "3")):
        assert main(["render", str(shot), "--out", str(tmp_path / run), "--frames", frames, *ADAPTIVE]) == 0
    path = tmp_path / "all" / "frames" / "tiny.0003.exr"
    assert path.read_bytes() == (tmp_path / "one" / "frames" / "tiny.0003.exr").read_bytes()
    data, header = read_exr(path)
    spp = data["spp"] if "spp" in data else data["spp.Y"]
    assert spp.dtype == np.float32 and spp.min() == 32 and spp.max() <= 128
    assert header["noiseThreshold"] == pytest.approx(0.05)
    assert (header["sppMin"], header["sppMax"], header["spp"]) == (32, 128, 128)
    assert header["sppMean"] == pytest.approx(float(spp.mean()))
    counts = dict(item.split(":") for item in header["sppPixels"].split(","))
    assert sum(int(c) for c in counts.values()) == 48 * 32
    plain = read_exr_header(path)
    assert plain["renderKey"] == header["renderKey"]


@pytest.mark.skipif(importlib.util.find_spec("pyoidn") is None, reason="pyoidn is not installed")
def test_a_denoised_adaptive_frame_keeps_its_render_where_cleaner_the_same_bytes_however_split(
    tmp_path, render_variant
):
    if not render_variant.startswith("llvm"):
        pytest.skip("adaptive sampling needs a JIT variant")
    shot = tmp_path / "tiny.toml"
    shot.write_text(tiny_shot(frames=3))
    # Its tiles that sample on reach 128 spp and more (denoise.KEEP_MIN_SPP): there the render is weighed.
    adaptive = ["--resolution", "48x32", "--spp", "512", "--noise-threshold", "0.01", "--min-spp", "32"]
    for run, frames in (("all", "2-3"), ("one", "3")):
        out = str(tmp_path / run)
        assert main(["render", str(shot), "--out", out, "--frames", frames, *adaptive, "--denoise"]) == 0
    path = tmp_path / "all" / "frames" / "tiny.0003.exr"
    assert path.read_bytes() == (tmp_path / "one" / "frames" / "tiny.0003.exr").read_bytes()
    data, header = read_exr(path)
    assert 0.0 < header["denoiseRenderKept"] < 1.0 and header["denoised"].startswith("oidn ")
    # The beauty is a mix, not the render alone (the noisy layer).
    assert not np.array_equal(data["RGBA"][..., :3], data["noisy"])
    assert main(["render", str(shot), "--out", str(tmp_path / "plain"), "--frames", "3", *adaptive]) == 0
    plain = read_exr_header(tmp_path / "plain" / "frames" / "tiny.0003.exr")
    assert "denoiseRenderKept" not in plain and plain["renderKey"] != header["renderKey"]


def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=cwd, env=env, capture_output=True, text=True)


def test_the_noise_threshold_option_in_a_fresh_process_and_its_misuse(tmp_path, render_variant):
    if not render_variant.startswith("llvm"):
        pytest.skip("adaptive sampling needs a JIT variant")
    shot = tmp_path / "tiny.toml"
    shot.write_text(tiny_shot(frames=2))
    done = run_cli("render", str(shot), "--out", "out", "--frames", "2", *ADAPTIVE, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert (tmp_path / "out" / "frames" / "tiny.0002.exr").is_file()
    for bad, needle in ((["--noise-threshold", "-1"], "--noise-threshold"),
                        (["--noise-threshold", "lots"], "--noise-threshold"),
                        (["--noise-threshold", "0.1", "--min-spp", "64", "--spp", "16"], "min_spp")):
        wrong = run_cli("render", str(shot), "--out", "bad", "--frames", "2", *bad, cwd=tmp_path)
        lines = wrong.stderr.strip().splitlines()
        assert wrong.returncode == 2 and len(lines) == 1 and needle in lines[0], wrong.stderr
        assert "Traceback" not in wrong.stderr
    assert not (tmp_path / "bad" / "frames").exists() or not list((tmp_path / "bad" / "frames").glob("*.exr"))
