"""The glass pane (surface.material = "pane") and the backplate seen through it (model.md section 8).

Physics checked on renders (96x54, 32 spp, fixed seeds): a water cap on the pane is a short
lens, so it shows the backplate 3 m behind it upside down; without drops the pane shows the
backplate (not black); the pane's IOR changes the image a little (the thin dielectric's
reflectance). Plus the keys' validation and the scene the pane builds.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pipeline.config import ShotError, parse_shot
from pipeline.geometry import surface_frame

RES = (96, 54)
SPP = 32


@pytest.fixture(scope="module")
def pane_case():
    from pipeline.testing.refcases import pane_background

    base = pane_background()
    return dataclasses.replace(base, shot=base.shot.with_overrides("render", resolution=RES))


def _render(scene, seed: int = 1) -> np.ndarray:
    from pipeline.testing.refcases import render_case

    return render_case(scene, SPP, seed)[0]


def _drop_pixels(scene) -> tuple[float, float, float]:
    """(column, row, contact radius) of the case's one drop in pixels (default camera, centred)."""
    from pipeline.render.camera import camera_placement

    shot = scene.shot
    place = camera_placement(shot)
    distance = float(np.linalg.norm(place.origin - place.target))
    per_metre = RES[0] / (2 * distance * math.tan(math.radians(shot.camera.fov) / 2))
    return RES[0] / 2, RES[1] / 2, float(scene.droplets["radius"][0]) * per_metre


def _redness(patch: np.ndarray) -> float:
    """> 0: the warm top of the backplate, < 0: its cool bottom."""
    return float((patch[..., 0] - patch[..., 2]).mean())


def test_a_drop_shows_the_background_upside_down(render_variant, pane_case):
    image = _render(pane_case)
    col, row, a = _drop_pixels(pane_case)
    c0, c1 = int(col - 0.4 * a), int(col + 0.4 * a)
    inside_top = image[int(row - 0.6 * a) : int(row - 0.15 * a), c0:c1]
    inside_bottom = image[int(row + 0.15 * a) : int(row + 0.6 * a), c0:c1]
    above = image[int(row - 2.0 * a) : int(row - 1.3 * a), c0:c1]
    below = image[int(row + 1.3 * a) : int(row + 2.0 * a), c0:c1]
    # Around the drop the backplate is the right way up ...
    assert _redness(above) > 0.3 and _redness(below) < -0.3
    # ... in it, upside down: its top shows the backplate's bottom and the other way round.
    assert _redness(inside_top) < -0.15, _redness(inside_top)
    assert _redness(inside_bottom) > 0.15, _redness(inside_bottom)


def test_the_drop_check_rejects_a_drop_that_does_not_invert(render_variant, pane_case):
    """The same measurement on a drop of IOR 1 (no lens): no inversion, so the check has teeth."""
    flat = dataclasses.replace(pane_case, shot=pane_case.shot.with_overrides("droplets", ior=1.0))
    image = _render(flat)
    col, row, a = _drop_pixels(flat)
    c0, c1 = int(col - 0.4 * a), int(col + 0.4 * a)
    assert _redness(image[int(row - 0.6 * a) : int(row - 0.15 * a), c0:c1]) > 0.15


def test_a_pane_without_drops_shows_the_background(render_variant, pane_case):
    from pipeline.testing.refcases import place_droplets

    dry = dataclasses.replace(pane_case, droplets=place_droplets(pane_case.shot, [], []))
    image = _render(dry)
    top, bottom = image[5 : RES[1] // 2 - 3], image[RES[1] // 2 + 3 : -5]
    assert image.mean() > 0.1, "the pane is black"
    assert _redness(top) > 0.3 and _redness(bottom) < -0.3
    # Left to right the backplate brightens (its gradient), through the glass too.
    assert image[:, -20:].mean() > 1.2 * image[:, :20].mean()


def test_the_pane_ior_changes_the_image_slightly(render_variant, pane_case):
    from pipeline.testing.refcases import place_droplets

    dry = dataclasses.replace(pane_case, droplets=place_droplets(pane_case.shot, [], []))
    denser = dataclasses.replace(dry, shot=dry.shot.with_overrides("surface", pane_ior=1.9))
    a, b = _render(dry).mean(), _render(denser).mean()
    # With the sky reflecting in the glass: denser glass reflects more of it and lets less of the
    # backplate through; the image changes by a few per cent, not by an order.
    assert 0.02 < abs(b / a - 1) < 0.2, b / a
    # With nothing to reflect, only the transmittance of a slab remains, 2n / (n^2 + 1):
    # 0.923 at 1.5, 0.826 at 1.9, a ratio of 0.895.
    unlit = {"type": "constant", "radiance": 0.0}
    a = _render(dataclasses.replace(dry, shot=dry.shot.with_overrides("light", **unlit))).mean()
    b = _render(dataclasses.replace(denser, shot=denser.shot.with_overrides("light", **unlit))).mean()
    assert b / a == pytest.approx(0.895, abs=0.02)


# --- keys and the scene -----------------------------------------------------------------------


def _shot(**sections):
    data = {"surface": {"texture": "flat", "material": "pane"}, "render": {"resolution": list(RES)}}
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    return parse_shot(data)


def test_pane_keys_default_and_validate():
    shot = parse_shot({})
    assert shot.surface.material == "opaque" and shot.surface.pane_ior == 1.5
    assert shot.background.image is None and shot.background.distance == 3.0 and shot.background.radiance == 1.0
    with pytest.raises(ShotError, match=r"background\.image: needs surface\.material = 'pane'"):
        parse_shot({"background": {"image": "street.png"}})
    with pytest.raises(ShotError, match=r"surface\.material"):
        parse_shot({"surface": {"material": "glass"}})
    with pytest.raises(ShotError, match=r"background\.distance"):
        parse_shot({"background": {"distance": 0.0}})
    with pytest.raises(ShotError, match=r"surface\.pane_ior"):
        parse_shot({"surface": {"pane_ior": 0.5}})


def test_background_image_is_resolved_and_checked(tmp_path):
    from pipeline.config import load_shot

    shot_file = tmp_path / "pane.toml"
    shot_file.write_text('[surface]\nmaterial = "pane"\n[background]\nimage = "missing.png"\n')
    with pytest.raises(ShotError, match=r"background\.image: file not found"):
        load_shot(shot_file)


def test_pane_keys_are_render_settings_not_simulation():
    shot = _shot()
    other = shot.with_overrides("surface", pane_ior=1.7)
    assert other.simulation_key() == shot.simulation_key()
    assert other.render_key("sim") != shot.render_key("sim")
    assert shot.with_overrides("background", distance=5.0).render_key("sim") != shot.render_key("sim")


def test_pane_scene_has_glass_and_a_backplate_behind_it(render_variant, pane_case):
    from pipeline.render.camera import camera_placement
    from pipeline.render.frame import frame_data
    from pipeline.render.pane import BACKGROUND_ID
    from pipeline.render.scene import SURFACE_ID, scene_dict

    s = pane_case
    first = frame_data(s.shot, s.surface, s.droplets, s.wetness)
    desc = scene_dict(s.shot, s.surface, first, pool_size=1, aovs=False)
    bsdf = desc[SURFACE_ID]["bsdf"]  # one wet-glass BSDF, dry where the film is not (trail.pane_film)
    assert bsdf["type"] == "wetglass" and bsdf["int_ior"] == 1.5 and bsdf["water_ior"] == s.shot.droplets.ior
    off = s.shot.with_overrides("trail", pane_film=0.0)
    desc_off = scene_dict(off, s.surface, frame_data(off, s.surface, s.droplets, s.wetness), pool_size=1, aovs=False)
    dry_glass = {"type": "thindielectric", "int_ior": 1.5, "ext_ior": pytest.approx(1.000277)}
    assert desc_off[SURFACE_ID]["bsdf"] == dry_glass
    plate = np.array(desc[BACKGROUND_ID]["to_world"].matrix, dtype=float)
    normal = np.asarray(surface_frame(s.shot.surface.tilt)[2])
    assert plate[:3, 3] @ normal == pytest.approx(-3.0, abs=1e-4)  # 3 m behind, away from the camera
    assert camera_placement(s.shot).origin @ normal > 0
    assert plate[:3, 2] @ normal == pytest.approx(1.0, abs=1e-5)  # emitting towards the pane


def test_patterned_pane_wraps_the_glass_in_the_normal_map(render_variant):
    from pipeline.render.frame import frame_data
    from pipeline.render.scene import SURFACE_ID, scene_dict
    from pipeline.testing.refcases import scene_of

    s = scene_of(_shot(surface={"texture": "patterned_glass", "bump_height": 0.001}))
    first = frame_data(s.shot, s.surface, s.droplets, s.wetness)
    bsdf = scene_dict(s.shot, s.surface, first, pool_size=0, aovs=False)[SURFACE_ID]["bsdf"]
    assert bsdf["type"] == "normalmap" and bsdf["bsdf"]["type"] == "wetglass"  # the film lies on the relief


def test_frame_updater_runs_on_a_pane(render_variant, pane_case):

    from pipeline.render.frame import frame_data
    from pipeline.render.scene import load_scene, scene_dict
    from pipeline.render.update import FILM_KEY, FrameUpdater

    s = pane_case
    first = frame_data(s.shot, s.surface, s.droplets, s.wetness)
    scene = load_scene(scene_dict(s.shot, s.surface, first, pool_size=2, aovs=False))
    updater = FrameUpdater(s.shot, scene, pool_size=2)
    # No roughness, base colour or coat on glass: only where the water film is, and its surface.
    assert updater.wetness_key is None and updater.film_key == FILM_KEY  # the film's one map
    updater.update(first)


def test_without_a_backplate_the_sky_shows_through(render_variant, pane_case):
    from pipeline.testing.refcases import place_droplets

    shot = pane_case.shot.with_overrides("background", image=None).with_overrides(
        "light", type="constant", radiance=0.5
    )
    image = _render(dataclasses.replace(pane_case, shot=shot, droplets=place_droplets(shot, [], [])))
    # Through the glass and reflected by it, a uniform sky is the sky: T + R = 1 for a lossless slab.
    assert image.mean() == pytest.approx(0.5, rel=0.03)


def test_the_droplet_mask_counts_drops_not_the_pane(render_variant):
    import mitsuba as mi

    from pipeline.render.integrators import droplet_coverage

    scene = mi.load_dict({
        "type": "scene",
        "sensor": {
            "type": "perspective", "fov": 30,
            "to_world": mi.ScalarTransform4f().look_at([0, 0, 3], [0, 0, 0], [0, 1, 0]),
            "film": {"type": "hdrfilm", "width": 16, "height": 16},
        },
        "surface": {"type": "rectangle", "bsdf": {"type": "thindielectric"}},
        "drop": {"type": "sphere", "radius": 0.2, "to_world": mi.ScalarTransform4f().translate([0, 0, 0.1]),
                 "bsdf": {"type": "dielectric"}},
    })
    mask = droplet_coverage(scene)
    assert 0.05 < mask.mean() < 0.6 and mask[0, 0] == 0.0 and mask[8, 8] == 1.0
