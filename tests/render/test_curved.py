"""The render of a curved surface (model.md 1, 5): the surface is its own mesh carrying the chart's
uv and the same wet material, each drop is a cap on the normal under it whose base follows the
curvature, and the default camera frames the object. Geometry checks in numpy; one tiny render."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.config import Shot, parse_shot
from pipeline.sim.surface import build_surface
from pipeline.surfaces import surface_kind
from pipeline.testing.refcases import place_droplets

ROOT = Path(__file__).resolve().parents[2]
RADIUS = 0.02


def bottle(**sections) -> Shot:
    data = {
        "shot": {"name": "curved", "frames": 2, "seed": 1},
        "surface": {"shape": "cylinder", "radius": RADIUS, "length": 0.1, "tilt": 90, "texture": "brick",
                    "bump_height": 0.0},
        "droplets": {"contact_angle": 70},
        "trail": {"resolution": 128},
        "render": {"resolution": [64, 36], "spp": 2, "droplet_geometry": "caps", "sampler": "independent"},
    }
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    return parse_shot(data, "test")


def frame_of(shot: Shot, uv, radius):
    from pipeline.render.frame import frame_data

    t = place_droplets(shot, np.asarray(uv, float).reshape(-1, 2), np.ravel(radius))
    return frame_data(shot, build_surface(shot.surface), t, np.zeros((64, 64), np.float32))


def base_radial(shot: Shot, frame, bend: bool) -> np.ndarray:
    """Distance from the bottle's axis of every cap vertex on its base (the lowest layer)."""
    from dataclasses import replace

    from pipeline.render.geometries.caps import cap_template, caps_positions

    if not bend:
        frame = replace(frame, bend=None)
    positions, _ = caps_positions(shot, frame, len(frame.radii))
    verts = positions.reshape(len(frame.radii), -1, 3).astype(np.float64)
    template = cap_template(shot.droplets.contact_angle, None)
    base = np.isclose(template.vertices[:, 2], template.vertices[:, 2].min())
    return np.hypot(verts[:, base, 0], verts[:, base, 1])


def test_a_caps_base_follows_the_curvature_of_a_bottle():
    """On a 2 cm radius a 2 mm drop's flat base would stand 0.1 mm off the glass at its rim; bent,
    every base vertex lies on the surface (within the base's 10 um sink and float32)."""
    shot = bottle()
    frame = frame_of(shot, [[0.5, 0.5], [0.1, 0.3], [0.8, 0.7]], [0.002, 0.002, 0.003])
    bent = base_radial(shot, frame, bend=True)
    assert np.all(np.abs(bent - RADIUS) < 1.5e-5), np.abs(bent - RADIUS).max()
    flat = base_radial(shot, frame, bend=False)
    assert np.abs(flat - RADIUS).max() > 5e-5  # the check sees a cap that does not bend


def test_each_drop_stands_on_the_normal_under_it():
    shot = bottle()
    uv = np.array([[0.5, 0.5], [0.25, 0.5], [0.9, 0.2]])
    frame = frame_of(shot, uv, [0.002] * 3)
    normals = surface_kind(shot.surface).axes(uv)[2]
    assert np.allclose(frame.normals, normals)
    # The sphere centres lie on the drops' normals, R cos(theta) below their feet.
    offset = frame.feet - frame.centres
    assert np.allclose(np.cross(offset, normals), 0, atol=1e-12)


@pytest.mark.parametrize("tilt", [0.0, 90.0])
def test_the_default_camera_frames_the_cylinder(tilt):
    from pipeline.render.camera import camera_placement, look_at_matrix

    shot = bottle(surface={"tilt": tilt}, render={"resolution": [160, 90]})
    place = camera_placement(shot)
    kind = surface_kind(shot.surface)
    u, v = np.meshgrid(np.linspace(0, 1, 73), np.linspace(0, 1, 11))
    points = kind.point(np.stack([u.ravel(), v.ravel()], -1))
    m = np.linalg.inv(look_at_matrix(place.origin, place.target, place.up))
    local = points @ m[:3, :3].T + m[:3, 3]
    tan_x = math.tan(math.radians(shot.camera.fov) / 2)
    x = local[:, 0] / local[:, 2] / tan_x
    y = local[:, 1] / local[:, 2] / (tan_x * 90 / 160)
    assert np.all(local[:, 2] > 0)
    assert np.abs(x).max() <= 1 and np.abs(y).max() <= 1  # all of it in the frame
    assert max(np.abs(x).max(), np.abs(y).max()) > 0.85  # and filling it along its longer side


def test_a_cylinder_renders_as_its_own_mesh_with_the_wet_material(render_variant):
    import mitsuba as mi

    from pipeline.render.scene import SURFACE_ID, load_scene, scene_dict
    from pipeline.render.update import wetness_key

    shot = bottle()
    surface = build_surface(shot.surface)
    wet = np.zeros((128, 80), np.float32)
    wet[:, 30:50] = 1.0  # a wet band down the front
    frame = frame_of(shot, [[0.5, 0.6]], [0.003])
    frame = type(frame)(**{**frame.__dict__, "wetness": wet})
    scene = load_scene(scene_dict(shot, surface.maps(), frame, 1, aovs=False))
    params = mi.traverse(scene)
    assert wetness_key(params) is not None  # the per-frame map is where the updater looks for it
    texcoords = np.asarray(params[f"{SURFACE_ID}.vertex_texcoords"]).reshape(-1, 2)
    assert texcoords.min() == 0.0 and texcoords.max() == 1.0
    image = np.asarray(mi.render(scene, spp=4, seed=1))
    assert image.shape[:2] == (36, 64) and np.isfinite(image).all()
    centre, corner = image[10:26, 28:36, :3].mean(), image[:4, :4, :3].mean()
    assert centre > 0.02 and abs(centre - corner) > 0.01  # the bottle stands out from the background


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True, text=True, env=env, cwd=ROOT)


def test_the_shipped_curved_shots_simulate_and_a_misplaced_key_exits_2(tmp_path):
    for name in ("handrail", "bottle", "sphere", "bonnet"):
        out = tmp_path / name
        proc = run_cli("simulate", str(ROOT / "scenes" / f"{name}.toml"), "--out", str(out), "--frames", "3")
        assert proc.returncode == 0, proc.stderr[-2000:]
        tables = sorted((out / "sim").glob("droplets.*.npz"))
        assert len(tables) == 3
        t = np.load(tables[-1])
        assert {"normal", "fate"} <= set(t.files)
        assert np.allclose(np.linalg.norm(t["normal"], axis=1), 1)
        stats = run_cli("stats", str(out))
        assert stats.returncode == 0 and "drops that left:" in stats.stdout, stats.stderr[-2000:]
    bad = tmp_path / "bad.toml"
    bad.write_text('[surface]\nshape = "cylinder"\nsize = [0.2, 0.2]\n')
    proc = run_cli("check", str(bad))
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert 'surface.size: read only by shapes "plane", "sheet", not "cylinder"' in proc.stderr


# --- a glass pane on a curved surface -----------------------------------------------------------


def split_plate(path: Path) -> Path:
    """A backplate red on its left half and blue on its right (linear 0.8), 64 x 32."""
    from pipeline.io.images import write_exr

    image = np.zeros((32, 64, 3), np.float32)
    image[:, :32, 0] = image[:, 32:, 2] = 0.8
    write_exr(path, {c: image[..., i] for i, c in enumerate("RGB")}, {})
    return path


@pytest.mark.parametrize("inside", [False, True], ids=["outside", "inside"])
def test_a_curved_pane_shows_the_backplate_through_its_glass(render_variant, tmp_path, inside):
    """A bottle of glass (thin dielectric on the cylinder's triangles) with drops on it: through its
    middle the camera sees the backplate behind it, red left and blue right, not the bottle's brick;
    from inside too (a windshield seen from the car), the plate then on the other side. The same
    bytes twice."""
    from pipeline.io.simframes import ShotPaths, write_droplets, write_surface_maps, write_trail
    from pipeline.render.loop import render_shot

    camera = {"position": [0.0, 0.02, 0.0], "target": [0.0, -1.0, 0.0]} if inside else {}
    plate = split_plate(tmp_path / "plate.exr")
    shots = {}
    for material in ("pane", "opaque"):
        extra = {"background": {"image": str(plate), "distance": 0.5}} if material == "pane" else {}
        shots[material] = bottle(surface={"material": material}, camera=camera, **extra,
                                 render={"resolution": [64, 36], "spp": 4})
    paths = ShotPaths(tmp_path / "sim")
    shot = shots["pane"]
    write_surface_maps(paths, build_surface(shot.surface).maps())
    for f in (1, 2):
        write_droplets(paths.droplets(f), **place_droplets(shot, [(0.52, 0.4), (0.45, 0.6)], [0.002, 0.003]))
        write_trail(paths.trail(f), np.zeros((64, 64), np.float32))

    def frame(s: Shot, name: str) -> np.ndarray:
        from pipeline.io.images import read_exr_rgb

        out = ShotPaths(tmp_path / name)
        render_shot(s, out, [2], render_variant, overwrite=True, sim=paths)
        return read_exr_rgb(out.frame(s.shot.name, 2))

    def shows_plate(image: np.ndarray) -> bool:
        # Either side of the bottle's middle (it fills the frame's middle third), away from the drops.
        left, right = image[22:30, 26:30].mean((0, 1)), image[22:30, 34:38].mean((0, 1))
        return left[0] > 3 * left[2] and right[2] > 3 * right[0] and min(left[0], right[2]) > 0.3

    assert shows_plate(frame(shots["pane"], "pane"))
    assert not shows_plate(frame(shots["opaque"], "opaque"))  # the check sees the opaque bottle
    again = ShotPaths(tmp_path / "pane")
    first = again.frame(shot.shot.name, 2).read_bytes()
    frame(shots["pane"], "pane")
    assert again.frame(shot.shot.name, 2).read_bytes() == first
