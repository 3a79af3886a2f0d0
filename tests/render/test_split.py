"""Splitting at the first drop or pane hit (render.split, DropletPathIntegrator.sample_split): the
same picture as choosing one branch at random, up to noise, with less noise where it splits.

96x54 at 128 spp, two seeds per render so each pixel's noise is measured; compared in blocks of
6 x 6 pixels (z-scores of the block means). The same comparison rejects drops of another index
of refraction (1: no drops to see), so it can fail."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.testing.shots import tiny_shot

BLOCK = 6
SPP = 128


def renderer(tmp_path: Path, variant: str, pane: bool, **render_keys):
    from pipeline.config import load_shot
    from pipeline.io.simframes import ShotPaths
    from pipeline.render.loop import ShotRenderer

    text = tiny_shot(frames=2, count=8)
    if pane:
        text = text.replace('texture = "brick"', 'texture = "flat"\nmaterial = "pane"')
    shot_file = tmp_path / "tiny.toml"
    shot_file.write_text(text)
    sim = tmp_path / "sim"
    if not sim.exists():
        assert main(["simulate", str(shot_file), "--out", str(sim)]) == 0
    shot = load_shot(shot_file).with_overrides("render", resolution=(96, 54), **render_keys)
    return ShotRenderer(shot, ShotPaths(sim), [2], variant)


def mean_and_variance(r) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) mean luminance-ish grey of two renders of other seeds, and the variance of that mean."""
    a, b = (r.render_frame(2, spp=SPP, seed=s)[..., :3].astype(np.float64).mean(-1) for s in (11, 12))
    return (a + b) / 2, (a - b) ** 2 / 4


def block_z(m1, v1, m2, v2) -> np.ndarray:
    h, w = (m1.shape[0] // BLOCK) * BLOCK, (m1.shape[1] // BLOCK) * BLOCK

    def blocks(x):
        return x[:h, :w].reshape(h // BLOCK, BLOCK, w // BLOCK, BLOCK)

    d = blocks(m1 - m2).mean((1, 3))
    var = blocks(v1 + v2).sum((1, 3)) / BLOCK**4
    return np.abs(d) / np.sqrt(np.maximum(var, 1e-12))


@pytest.mark.parametrize("pane", [False, True], ids=["drops", "pane"])
def test_splitting_keeps_the_picture_and_lowers_the_noise(tmp_path, render_variant, pane):
    if not render_variant.startswith("llvm"):
        pytest.skip("droplet_path (the splitting) runs in the JIT variants")
    plain = mean_and_variance(renderer(tmp_path, render_variant, pane, split=False))
    split_renderer = renderer(tmp_path, render_variant, pane, split=True)
    assert "split=True" in str(split_renderer.scene.integrator())
    split = mean_and_variance(split_renderer)
    z = block_z(*split, *plain)
    # 144 blocks: 4.5 sigma is a false alarm about once in 10^3 runs of this test.
    assert z.max() < 4.5, z.max()
    np.testing.assert_allclose(split[0].mean(), plain[0].mean(), rtol=0.01)
    assert split[1].mean() < 0.8 * plain[1].mean()  # splitting removes the choice's noise
    # The same comparison sees drops that do not refract (ior 1: no lens, no reflection).
    shot = split_renderer.shot.with_overrides("droplets", ior=1.0)
    split_renderer.shot = shot
    from pipeline.render.loop import ShotRenderer

    glass = mean_and_variance(ShotRenderer(shot, split_renderer.sim, [2], render_variant))
    assert block_z(*glass, *plain).max() > 4.5


def test_split_is_on_by_default_in_the_render_key_and_off_without_droplet_path():
    from pipeline.config import parse_shot

    base = parse_shot({"shot": {"name": "k"}})
    assert base.render.splits
    assert base.render_key("s") != base.with_overrides("render", split=False).render_key("s")
    plain = base.with_overrides("render", transparent_shadows=False)  # Mitsuba's path: no splitting
    assert not plain.render.splits
    assert plain.render_key("s") == plain.with_overrides("render", split=False).render_key("s")


def test_paths_end_only_on_lights_that_reflect_nothing(tmp_path, render_variant):
    """The window and the backplate (black diffuse) end a path; a light that also reflects does not."""
    if not render_variant.startswith("llvm"):
        pytest.skip("droplet_path runs in the JIT variants")
    import mitsuba as mi

    from pipeline.config import load_shot
    from pipeline.io.simframes import ShotPaths
    from pipeline.render.integrators import _black_emitters
    from pipeline.render.loop import ShotRenderer
    from pipeline.testing.checkout import scenes_dir

    renderer(tmp_path, render_variant, pane=True)  # writes tiny.toml and its simulation
    street = scenes_dir() / "backplates" / "street.png"
    shot_file = tmp_path / "street.toml"
    shot_file.write_text(f'{(tmp_path / "tiny.toml").read_text()}\n[background]\nimage = "{street}"\n')
    r = ShotRenderer(load_shot(shot_file).with_overrides("render", resolution=(96, 54)), ShotPaths(tmp_path / "sim"),
                     [2], render_variant)
    ends = {str(p) for p in _black_emitters(r.scene)}
    by_id = {s.id(): str(mi.ShapePtr(s)) for s in r.scene.shapes()}
    assert {by_id["window"], by_id["background"]} <= ends, by_id
    assert by_id["surface"] not in ends
    grey = mi.load_dict({"type": "scene", "lamp": {
        "type": "rectangle", "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 1.0}},
        "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.5}}}})
    assert _black_emitters(grey) == []


def test_a_second_split_inside_the_drops_keeps_the_picture_and_lowers_their_noise(tmp_path, render_variant,
                                                                                  monkeypatch):
    """Through a pane, light inside a drop (its second interface: the glass under it, its far side)
    splits too (integrators.SPLIT_DEPTH_THROUGH_GLASS): the same picture as splitting once, with
    less noise. On an opaque wall a path splits once (its second interface is the wall)."""
    if not render_variant.startswith("llvm"):
        pytest.skip("droplet_path (the splitting) runs in the JIT variants")
    import pipeline.render.integrators as integrators

    assert integrators.SPLIT_DEPTH_THROUGH_GLASS == 2
    r = renderer(tmp_path, render_variant, pane=True, split=True)
    assert "split_depth=2" in str(r.scene.integrator())
    twice = mean_and_variance(r)
    monkeypatch.setattr(integrators, "SPLIT_DEPTH_THROUGH_GLASS", 1)  # read when the scene is built
    once_renderer = renderer(tmp_path, render_variant, pane=True, split=True)
    assert "split_depth=1" in str(once_renderer.scene.integrator())
    once = mean_and_variance(once_renderer)
    assert block_z(*twice, *once).max() < 4.5
    assert twice[1].mean() < 0.5 * once[1].mean(), (twice[1].mean(), once[1].mean())  # measured: 0.1
    monkeypatch.undo()
    (tmp_path / "wall").mkdir()
    wall = renderer(tmp_path / "wall", render_variant, pane=False, split=True)
    assert "split_depth=1" in str(wall.scene.integrator())


def test_a_frame_split_twice_through_the_pane_is_the_same_bytes_on_one_drjit_thread(tmp_path, render_variant):
    import drjit as dr

    if not render_variant.startswith("llvm"):
        pytest.skip("droplet_path (the splitting) runs in the JIT variants")
    threads = dr.thread_count()
    if threads < 2:
        pytest.skip("drjit runs on one thread here")
    r = renderer(tmp_path, render_variant, pane=True, split=True)
    assert "split_depth=2" in str(r.scene.integrator())
    images = [r.render_frame(2, spp=16), r.render_frame(2, spp=16)]
    dr.set_thread_count(1)
    try:
        images.append(r.render_frame(2, spp=16))
    finally:
        dr.set_thread_count(threads)
    assert images[0].tobytes() == images[1].tobytes() == images[2].tobytes()
