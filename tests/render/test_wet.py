"""Wet porous ground (trail.wet_model = "porous", model.md 6): darker and at least as saturated as
dry, from water in the pores and total internal reflection in the film (Lekner & Dorf 1988;
Jensen et al. 1999); film ground keeps its plain darkening."""

from __future__ import annotations

import numpy as np

from pipeline.render.frame import porous_wet_albedo


def _saturation(rgb: np.ndarray) -> np.ndarray:
    return (rgb.max(-1) - rgb.min(-1)) / rgb.max(-1)


def test_porous_wet_albedo_is_darker_more_saturated_and_keeps_the_hue_order():
    rng = np.random.default_rng(1)
    albedo = rng.uniform(0.02, 0.9, (500, 3))
    wet = porous_wet_albedo(albedo, 0.7).astype(np.float64)
    assert np.all(wet < albedo)
    assert np.all(_saturation(wet) >= _saturation(albedo) - 1e-6)
    assert np.array_equal(np.argsort(wet, axis=-1), np.argsort(albedo, axis=-1))
    grey = np.full((1, 3), 0.4)
    assert np.ptp(porous_wet_albedo(grey, 0.7)) == 0.0  # a grey stays grey
    # Less scattering in the pores, darker still; with none lost (1) only the film's trapping remains:
    # a (1 - r_i) / (1 - a r_i) for r_i = 1 - (1 - 0.066) / 1.333^2.
    assert np.all(porous_wet_albedo(albedo, 0.4) < wet)
    r_i = 1 - (1 - 0.066) / 1.333**2
    np.testing.assert_allclose(porous_wet_albedo(albedo, 1.0), albedo * (1 - r_i) / (1 - albedo * r_i), rtol=1e-5)




def test_a_wet_track_on_the_pane_shows_in_its_reflection(render_variant):
    import mitsuba as mi

    from pipeline.render.frame import frame_data
    from pipeline.render.scene import load_scene, scene_dict
    from pipeline.render.update import FILM_KEY, FrameUpdater
    from pipeline.testing.refcases import pane_background

    case = pane_background()
    shot = case.shot.with_overrides("render", resolution=(48, 48), spp=64)
    shot = shot.with_overrides("trail", pane_film=2e-4)
    droplets = {k: v[:0] for k, v in case.droplets.items()}
    rows, cols = case.wetness.shape
    wet = np.zeros((rows, cols), np.float32)
    wet[:, cols // 4 : cols // 2] = 1.0  # a track over u in [0.25, 0.5]
    dry_frame = frame_data(shot, case.surface, droplets, np.zeros_like(wet))
    wet_frame = frame_data(shot, case.surface, droplets, wet)
    scene = load_scene(scene_dict(shot, case.surface, dry_frame, 0))
    params = mi.traverse(scene)
    assert FILM_KEY in params  # the film (coverage, slopes) of the one wet-glass BSDF
    dry_img = np.array(mi.render(scene, spp=64, seed=1))[..., :3]
    FrameUpdater(shot, scene, 0).update(wet_frame)  # the per-frame update swaps the film in place
    wet_img = np.array(mi.render(scene, spp=64, seed=1))[..., :3]
    change = np.abs(wet_img - dry_img).mean(axis=(0, 2))
    w = change.shape[0]
    # The pane fills most of the frame: columns over the track change, columns far from it do not.
    on = change[int(0.3 * w) : int(0.45 * w)].mean()
    off = change[int(0.65 * w) : int(0.9 * w)].mean()
    assert on > 5 * max(off, 1e-6)
