"""The wet surface (model.md 6): every wet parameter is a `wetmix` of its dry and fully wet value by
the trail's wetness, looked up per shading point (pipeline/render/wetmix.py), all sharing one
wetness bitmap that a frame updates in place."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.config import parse_shot
from pipeline.io.simframes import SurfaceMaps
from pipeline.render.frame import frame_data, porous_wet_albedo, wet_material
from pipeline.testing.lookup import texture_values

NO_DROPS = {"alive": np.zeros(0, bool), "radius": np.zeros(0), "position": np.zeros((0, 3))}


def _bitmap(data):
    """A loaded bitmap texture of `data` (loaded once: load_dict takes the dict's tensor)."""
    import mitsuba as mi

    from pipeline.render.plugins import bitmap

    return mi.load_dict(bitmap(np.asarray(data, np.float32), raw=True))


def test_wetmix_is_the_lerp_of_its_textures_by_the_clipped_wetness(render_variant):
    import mitsuba as mi

    from pipeline.render.wetmix import register

    rng = np.random.default_rng(3)
    dry, wet = (_bitmap(rng.random((13, 17, 3))) for _ in range(2))
    wetness = _bitmap(rng.uniform(-0.3, 1.3, (9, 11)))  # beyond [0, 1] on purpose: the mix clips
    uv = rng.random((200, 2))
    mix = mi.load_dict({"type": register(), "dry": dry, "wet": wet, "wetness": wetness})
    d, w = texture_values(dry, uv), texture_values(wet, uv)
    weight = np.clip(texture_values(wetness, uv, 1), 0, 1)
    assert (weight == 0).any() and (weight == 1).any() and ((weight > 0) & (weight < 1)).any()
    np.testing.assert_allclose(texture_values(mix, uv), d + (w - d) * weight, atol=1e-6)
    # Numbers nest as constants; eval_1 mixes single channels alike.
    rough = mi.load_dict({"type": register(), "dry": 0.7, "wet": 0.1, "wetness": wetness})
    np.testing.assert_allclose(texture_values(rough, uv, 1), 0.7 + (0.1 - 0.7) * weight, atol=1e-6)


def _shot(wet_model: str, **trail):
    return parse_shot({
        "shot": {"name": "unit", "frames": 2}, "surface": {"texture": "flat", "size": [0.1, 0.1]},
        "trail": {"resolution": 8, "wet_model": wet_model, "wet_darkening": 0.3, **trail},
    })


def test_the_wet_material_darkens_porous_ground_by_its_pores_and_film_ground_plainly():
    albedo = np.tile(np.array([0.5, 0.2, 0.1], np.float32), (8, 8, 1))
    maps = SurfaceMaps(albedo=albedo, normal_map=np.full((8, 8, 3), 0.5, np.float32))
    porous = wet_material(_shot("porous"), maps)
    np.testing.assert_array_equal(porous.dry_color, albedo)
    np.testing.assert_allclose(porous.wet_color, porous_wet_albedo(albedo, 0.5), rtol=1e-6)
    assert porous.tinted
    film = wet_material(_shot("film"), maps)
    np.testing.assert_allclose(film.wet_color, 0.7 * albedo, rtol=1e-6)  # 1 - wet_darkening
    assert not film.tinted


@pytest.mark.parametrize("wet_model", ["film", "porous"])
def test_every_wet_parameter_mixes_by_one_shared_wetness_that_a_frame_updates(render_variant, wet_model):
    """Base colour, roughness, coat and (porous) tint read the frame's W where they are looked up:
    at a dry texel the dry value, at a wet one the wet value; a new frame's W moves all of them."""
    import mitsuba as mi

    from pipeline.render.scene import scene_dict
    from pipeline.render.update import FrameUpdater

    shot = _shot(wet_model, wet_coat=0.4, wet_roughness=0.05, dry_roughness=0.8)
    albedo = np.tile(np.array([0.5, 0.2, 0.1], np.float32), (8, 8, 1))
    maps = SurfaceMaps(albedo=albedo, normal_map=np.full((8, 8, 3), 0.5, np.float32))
    wet = np.zeros((8, 8), np.float32)
    wet[:, :4] = 1.0  # the left half (u < 0.5) wet
    scene = mi.load_dict(scene_dict(shot, maps, frame_data(shot, maps, NO_DROPS, wet), 0, aovs=False))
    updater = FrameUpdater(shot, scene, 0)
    assert updater.wetness_key is not None and updater.wetness_key.endswith(".wetness.data")
    keys = list(mi.traverse(scene).keys())
    assert sum(k.endswith(".wetness.data") for k in keys) == 1, keys  # one map, shared by every mix

    uv = np.array([[0.2, 0.5], [0.8, 0.5]])  # a wet texel, a dry one
    material = wet_material(shot, maps)
    textures = _textures(shot, maps, frame_data(shot, maps, NO_DROPS, wet))
    base = texture_values(textures["base_color"], uv)
    np.testing.assert_allclose(base[0], material.wet_color[0, 0], rtol=1e-5)
    np.testing.assert_allclose(base[1], albedo[0, 0], rtol=1e-5)
    np.testing.assert_allclose(texture_values(textures["roughness"], uv, 1)[:, 0], [0.05, 0.8], atol=1e-6)
    np.testing.assert_allclose(texture_values(textures["clearcoat"], uv, 1)[:, 0], [0.4, 0.0], atol=1e-6)
    assert ("spec_tint" in textures) == (wet_model == "porous")
    # A frame's update swaps W in the loaded scene, and every parameter follows: wet ground is
    # darker, so the darker half changes sides with the wetness.
    left_wet = _halves(scene)
    updater.update(frame_data(shot, maps, NO_DROPS, 1.0 - wet))
    right_wet = _halves(scene)
    assert left_wet[0] < right_wet[0] and left_wet[1] > right_wet[1]


def _textures(shot, maps, first) -> dict:
    """The principled BSDF's wet parameter textures of the scene dict, loaded."""
    import mitsuba as mi

    from pipeline.render.scene import opaque_bsdf

    principled = opaque_bsdf(shot, maps, first)["bsdf"]
    return {k: mi.load_dict(v) for k, v in principled.items() if isinstance(v, dict)}


def _halves(scene) -> tuple[float, float]:
    """Mean luminance of the left and right halves of a render of the scene."""
    import mitsuba as mi

    image = np.array(mi.render(scene, spp=8, seed=1))[..., :3].mean(-1)
    half = image.shape[1] // 2
    return float(image[:, :half].mean()), float(image[:, half:].mean())
