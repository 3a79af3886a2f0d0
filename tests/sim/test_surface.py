"""The surface (pipeline/sim/surface.py, textures.py): procedural textures, PBR texture sets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from pipeline.config import PROCEDURAL_TEXTURES, ShotError, SurfaceSection, load_shot, parse_shot
from pipeline.io.simframes import ShotPaths, read_surface_maps, write_surface_maps
from pipeline.sim.surface import build_surface, map_normals, relative_luminance
from pipeline.sim.textures import PROCEDURAL, tileable_noise

SIZE = (0.3, 0.2)


def section(**keys) -> SurfaceSection:
    return SurfaceSection(size=SIZE, resolution=96, bump_height=0.003, **keys)


def seam_ratio(a: np.ndarray, axis: int) -> float:
    """The jump across the wrap-around edge over the mean jump between neighbours inside."""
    a = a.reshape(a.shape[0], a.shape[1], -1)
    inner = np.abs(np.diff(a, axis=axis)).mean()
    first, last = np.take(a, 0, axis=axis), np.take(a, -1, axis=axis)
    return float(np.abs(first - last).mean() / inner)


@pytest.mark.parametrize("name", PROCEDURAL_TEXTURES)
def test_procedural_textures_tile_and_are_seeded(name):
    one = build_surface(section(texture=name), seed=3)
    again = build_surface(section(texture=name), seed=3)
    other = build_surface(section(texture=name), seed=4)
    assert one.albedo.shape == (64, 96, 3) and one.height.shape == (64, 96)
    assert one.albedo.dtype == np.float32 and np.isfinite(one.height).all()
    np.testing.assert_array_equal(one.albedo, again.albedo)
    np.testing.assert_array_equal(one.height, again.height)
    assert not np.array_equal(one.height, other.height)
    for field in (one.albedo, one.height):
        for axis in (0, 1):  # left/right and top/bottom edges meet like neighbouring texels
            assert seam_ratio(field, axis) < 2.0, (name, axis)
    assert abs(one.height.mean()) < 1e-9 and 0 < np.ptp(one.height) < 3 * 0.003


def test_tileable_noise_is_periodic_and_a_plain_crop_is_not():
    n = tileable_noise(80, 120, 12.0, seed=1)
    assert seam_ratio(n, 0) < 2.0 and seam_ratio(n, 1) < 2.0
    # The check can fail: a non-periodic field (a crop of the same noise) has a seam.
    crop = tileable_noise(80, 240, 12.0, seed=1)[:, :120]
    assert seam_ratio(crop, 1) > 3.0


def test_brick_mortar_is_recessed_and_differs_in_colour():
    tex = PROCEDURAL["brick_wall"](256, 256, (0.3, 0.3), 7, 0.003)
    lum = relative_luminance(tex.albedo)
    # Mortar: the grey texels (channels close together); brick: the red ones.
    red = tex.albedo[..., 0] / np.maximum(tex.albedo[..., 2], 1e-6)
    mortar, brick = red < 1.5, red > 3.0
    assert mortar.mean() > 0.05 and brick.mean() > 0.5
    assert tex.height[mortar].mean() < tex.height[brick].mean() - 0.002
    assert abs(lum[mortar].mean() - lum[brick].mean()) > 0.01


def test_default_texture_is_the_procedural_brick_wall_and_old_builtins_still_work():
    assert SurfaceSection().texture == "brick_wall"
    for name in ("brick", "gravel", "grass", "flat", "sine"):
        s = build_surface(section(texture=name))
        assert np.isfinite(s.normals).all()


# --- photos and PBR sets -------------------------------------------------------------------------


def write_png(path: Path, rgb8: np.ndarray) -> Path:
    Image.fromarray(rgb8.astype(np.uint8)).save(path)
    return path


def grey_ramp(rows=32, cols=48) -> np.ndarray:
    g = np.linspace(30, 220, cols)[None, :].repeat(rows, 0)
    return np.repeat(np.round(g)[..., None], 3, axis=2)


def test_invert_height_flips_the_luminance_height(tmp_path):
    photo = write_png(tmp_path / "photo.png", grey_ramp())
    plain = build_surface(section(texture=str(photo)))
    flipped = build_surface(section(texture=str(photo), invert_height=True))
    np.testing.assert_allclose(flipped.height, -plain.height)
    assert plain.height[:, -1].mean() > plain.height[:, 0].mean()


def test_height_map_is_scaled_by_bump_height(tmp_path):
    colour = write_png(tmp_path / "color.png", np.full((32, 48, 3), 128))
    height = write_png(tmp_path / "height.png", grey_ramp())
    grey = np.round(np.linspace(30, 220, 48)) / 255.0
    for bump in (0.001, 0.004):
        s = build_surface(SurfaceSection(size=SIZE, bump_height=bump, base_color=str(colour), height_map=str(height)))
        expected = bump * (grey - grey.mean())
        np.testing.assert_allclose(s.height[0], expected, atol=1e-7)
        assert s.normals[..., 0].mean() < 0  # rising to the right: normals lean left


def test_directx_normal_map_decodes_like_opengl_with_green_flipped(tmp_path):
    rng = np.random.default_rng(0)
    n = rng.normal(0, 0.3, (24, 32, 3))
    n[..., 2] = 1.0
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    gl = np.round((n + 1) / 2 * 255)
    dx = gl.copy()
    dx[..., 1] = 255 - gl[..., 1]
    colour = write_png(tmp_path / "color.png", np.full((24, 32, 3), 150))
    gl_path = write_png(tmp_path / "gl.png", gl)
    dx_path = write_png(tmp_path / "dx.png", dx)
    a = build_surface(SurfaceSection(size=SIZE, base_color=str(colour), normal_map=str(gl_path)))
    b = build_surface(
        SurfaceSection(size=SIZE, base_color=str(colour), normal_map=str(dx_path), normal_convention="directx")
    )
    np.testing.assert_allclose(a.normals, b.normals, atol=2e-5)
    # ... and they are the image's normals (8-bit quantised), in our +x = +u, +y = +v frame.
    np.testing.assert_allclose(a.normals, map_normals(gl / 255.0, "opengl"), atol=2e-5)
    assert np.abs(a.normals - n).max() < 0.02
    # Read as OpenGL, the DirectX map would tilt every normal the other way in y.
    wrong = build_surface(SurfaceSection(size=SIZE, base_color=str(colour), normal_map=str(dx_path)))
    assert np.abs(wrong.normals[..., 1] + a.normals[..., 1]).max() < 0.02


def test_roughness_map_is_written_to_sim_and_used(tmp_path):
    from pipeline.render.frame import wet_material

    colour = write_png(tmp_path / "color.png", np.full((32, 48, 3), 150))
    rough8 = np.repeat(np.linspace(20, 230, 48)[None, :, None].repeat(32, 0), 3, axis=2).round()
    rough = write_png(tmp_path / "rough.png", rough8)
    shot = parse_shot({
        "surface": {"size": list(SIZE), "base_color": str(colour), "roughness_map": str(rough)},
        "trail": {"resolution": 48, "wet_roughness": 0.02},
    })
    surface = build_surface(shot.surface, seed=shot.shot.seed)
    np.testing.assert_allclose(surface.roughness[0], rough8[0, :, 0] / 255.0, atol=1e-5)
    paths = ShotPaths(tmp_path / "out")
    paths.sim.mkdir(parents=True)
    write_surface_maps(paths, surface.maps())
    assert paths.roughness.is_file()
    back = read_surface_maps(paths)
    np.testing.assert_array_equal(back.roughness, surface.roughness)
    material = wet_material(shot, back)  # dry: the map, wet: wet_roughness (the render mixes them by W)
    np.testing.assert_array_equal(material.dry_roughness, back.roughness)
    assert material.wet_roughness == 0.02
    # Without a roughness map a re-simulation removes the stale file.
    write_surface_maps(paths, build_surface(section(texture="flat")).maps())
    assert not paths.roughness.exists() and read_surface_maps(paths).roughness is None


# --- configuration -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "keys, message",
    [
        (
            {"base_color": "c.png", "height_map": "h.png", "normal_map": "n.png"},
            "surface.normal_map: cannot be combined",
        ),
        ({"height_map": "h.png"}, "surface.height_map: needs base_color"),
        ({"roughness_map": "r.png"}, "surface.roughness_map: needs base_color"),
        ({"texture": "flat", "base_color": "c.png"}, "surface.texture: 'flat' cannot be combined with base_color"),
        ({"base_color": "c.png", "normal_map": "n.png", "invert_height": True}, "surface.invert_height: applies"),
        ({"texture": "stone", "invert_height": True}, "surface.invert_height: the built-in 'stone'"),
        ({"base_color": "c.png", "normal_convention": "vulkan"}, "surface.normal_convention"),
    ],
)
def test_texture_set_errors_name_the_key(keys, message):
    with pytest.raises(ShotError, match=message.replace("(", r"\(")) as err:
        parse_shot({"surface": keys}, "shot.toml")
    assert "\n" not in str(err.value)


def test_texture_set_paths_resolve_check_and_hash(tmp_path):
    colour = write_png(tmp_path / "color.png", np.full((8, 8, 3), 100))
    normal = write_png(tmp_path / "normal.png", np.full((8, 8, 3), [128, 128, 255]))
    shot_file = tmp_path / "shot.toml"
    shot_file.write_text('[surface]\nbase_color = "color.png"\nnormal_map = "normal.png"\n')
    shot = load_shot(shot_file)
    assert shot.surface.base_color == str(colour) and shot.surface.normal_map == str(normal)
    key = shot.simulation_key()
    write_png(normal, np.full((8, 8, 3), [140, 128, 250]))
    assert load_shot(shot_file).simulation_key() != key  # the image's bytes are hashed
    shot_file.write_text('[surface]\nbase_color = "color.png"\nroughness_map = "missing.png"\n')
    with pytest.raises(ShotError, match="surface.roughness_map: file not found"):
        load_shot(shot_file)


def test_the_curved_kernels_version_is_in_every_curved_charts_key_and_in_no_planes(monkeypatch):
    import pipeline.config as config

    shots = {shape: parse_shot({"surface": {"shape": shape}} if shape != "plane" else {}, "shot.toml")
             for shape in ("plane", "cylinder", "sphere")}
    keys = {shape: shot.simulation_key() for shape, shot in shots.items()}
    monkeypatch.setattr(config, "CURVED_CHART_VERSION", config.CURVED_CHART_VERSION + 1)
    assert shots["plane"].simulation_key() == keys["plane"]
    assert shots["cylinder"].simulation_key() != keys["cylinder"]
    assert shots["sphere"].simulation_key() != keys["sphere"]
