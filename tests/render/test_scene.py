"""The render scene (pipeline/render/scene.py and the camera, lights, pane and geometry modules it
assembles): the dict without rendering, then what Mitsuba sees.

Renders are tiny (<= 96x54, <= 32 spp, fixed seeds). Each image check is paired with a deliberately
broken variant (flipped normal map, ior 1, swapped roughness, a per-frame constant change) that the
same check must reject, so none of them can pass by construction.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pipeline.config import Shot, parse_shot
from pipeline.geometry import surface_frame
from pipeline.io.simframes import ShotPaths, write_droplets, write_surface_maps, write_trail
from pipeline.sim.sampling import sample_normals as sample_normals_numpy
from pipeline.sim.surface import Surface, build_surface, decode_normals, encode_normals, tangent_normals
from pipeline.testing.lookup import texture_values

RES = (96, 54)


def small_shot(**sections) -> Shot:
    data = {
        "shot": {"name": "unit", "frames": 4, "seed": 1},
        "surface": {"texture": "brick", "size": [0.2, 0.2], "tilt": 90},
        "trail": {"resolution": 64},
        "render": {"resolution": list(RES), "spp": 16},
    }
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    return parse_shot(data)


def droplet_table(uv: np.ndarray, radius: np.ndarray, shot: Shot, alive=None) -> dict[str, np.ndarray]:
    """A droplet frame (model.md section 7) at surface coordinates uv (n, 2)."""
    from pipeline.testing.refcases import place_droplets

    table = place_droplets(shot, uv, np.ravel(radius))
    if alive is not None:
        table["alive"] = np.asarray(alive, bool)
    return table


def first_frame(shot: Shot, surface: Surface, uv, radius, wetness=None):
    from pipeline.render.frame import frame_data

    wet = np.zeros((64, 64), np.float32) if wetness is None else wetness
    return frame_data(shot, surface, droplet_table(np.asarray(uv), np.asarray(radius), shot), wet)


def transform_point(matrix, p) -> np.ndarray:
    m = np.array(matrix.matrix, dtype=np.float64)
    return (m @ np.append(p, 1.0))[:3]


# --- the dictionary ------------------------------------------------------------------------------


def test_scene_dict_plugins_sizes_and_transforms(render_variant):
    import mitsuba as mi

    from pipeline.geometry import centre_depth, sphere_radius
    from pipeline.render.geometries.base import PARK_RADIUS
    from pipeline.render.geometries.spheres import drop_key
    from pipeline.render.scene import scene_dict

    shot = small_shot(droplets={"contact_angle": 60.0}, render={"droplet_geometry": "spheres"})
    surface = build_surface(shot.surface)
    radii = np.array([0.002, 0.004])
    first = first_frame(shot, surface, [[0.3, 0.7], [0.6, 0.2]], radii)
    d = scene_dict(shot, surface, first, pool_size=5)

    assert d["integrator"] == {"type": "droplet_path", "max_depth": 12, "eta": pytest.approx(1.333 / 1.000277),
                               "split": True}
    assert d["sensor"]["type"] == "perspective"
    assert (d["sensor"]["film"]["width"], d["sensor"]["film"]["height"]) == RES
    rect = d["surface"]
    assert rect["type"] == "rectangle" and rect["bsdf"]["type"] == "normalmap"
    principled = rect["bsdf"]["bsdf"]
    assert principled["type"] == "principled"
    nm = np.array(rect["bsdf"]["normalmap"]["data"])
    assert nm.shape == surface.normal_map.shape and rect["bsdf"]["normalmap"]["raw"]
    # Mitsuba reads row 0 at v = 0, our maps keep v = 1 in row 0: the data must arrive flipped.
    np.testing.assert_array_equal(nm[0], surface.normal_map[-1])
    # Each wet parameter mixes its dry and wet value by the one wetness map (render/wetmix.py).
    wetness = principled["roughness"]["wetness"]
    assert principled["roughness"]["type"] == principled["base_color"]["type"] == "wetmix"
    assert principled["base_color"]["wetness"] is wetness
    assert np.array(mi.traverse(wetness)["data"]).shape == (64, 64, 1)
    assert np.array(principled["base_color"]["dry"]["data"]).shape == surface.albedo.shape

    # Rectangle corners land on the surface's corners: local x -> +u, local y -> +v (up the wall).
    m = rect["to_world"]
    np.testing.assert_allclose(transform_point(m, [1, 1, 0]), [0.1, 0.0, 0.1], atol=1e-6)
    np.testing.assert_allclose(transform_point(m, [-1, -1, 0]), [-0.1, 0.0, -0.1], atol=1e-6)
    np.testing.assert_allclose(transform_point(m, [0, 0, 1]), [0.0, -1.0, 0.0], atol=1e-6)

    # Spheres: R = a / sin(theta), centre R cos(theta) behind the surface (model.md section 5).
    drops = [k for k in d if k.startswith("drop")]
    assert len(drops) == 5 and all(d[k]["type"] == "sphere" for k in drops)
    assert d["water"] == {"type": "dielectric", "int_ior": 1.333, "ext_ior": pytest.approx(1.000277)}
    normal = np.array(surface_frame(90)[2])
    for i, a in enumerate(radii):
        tw = np.array(d[drop_key(i)]["to_world"].matrix, dtype=np.float64)
        assert tw[0, 0] == pytest.approx(sphere_radius(a, 60.0), rel=1e-6)
        expected = first.centres[i]
        np.testing.assert_allclose(tw[:3, 3], expected, atol=1e-7)
        # The centre sits R cos(theta) behind the surface point, along -N'.
        assert np.dot(tw[:3, 3], normal) == pytest.approx(-centre_depth(a, 60.0), abs=1e-7)
    for i in range(2, 5):  # parked: tiny and behind the (opaque) surface
        tw = np.array(d[drop_key(i)]["to_world"].matrix, dtype=np.float64)
        assert tw[0, 0] == pytest.approx(PARK_RADIUS) and np.dot(tw[:3, 3], normal) < 0

    with pytest.raises(ValueError, match="pool"):
        scene_dict(shot, surface, first, pool_size=1)


def test_default_camera_frames_the_surface_and_thin_lens_when_asked(render_variant):
    from pipeline.render.camera import camera_placement
    from pipeline.render.scene import scene_dict

    for tilt in (90.0, 45.0, 0.0):
        shot = small_shot(surface={"tilt": tilt, "size": [0.4, 0.3]})
        place = camera_placement(shot)
        view = (place.target - place.origin) / np.linalg.norm(place.target - place.origin)
        right = np.cross(view, place.up)
        right /= np.linalg.norm(right)
        up = np.cross(right, view)
        tan_x = math.tan(math.radians(shot.camera.fov / 2))
        tan_y = tan_x * RES[1] / RES[0]
        x_axis, v_axis, _ = (np.asarray(a) for a in surface_frame(tilt))
        extents = []
        for su in (-0.2, 0.2):
            for sv in (-0.15, 0.15):
                rel = su * x_axis + sv * v_axis - place.origin
                depth = rel @ view
                extents.append(max(abs(rel @ right / depth) / tan_x, abs(rel @ up / depth) / tan_y))
        # Every corner is in view and the surface fills the frame (within the framing margin).
        assert max(extents) < 1.0 and max(extents) > 0.9

        # framing = "fill": no background shows; the tighter side just overflows the frame.
        filled = camera_placement(shot.with_overrides("camera", framing="fill"))
        assert np.allclose((filled.target - filled.origin) / np.linalg.norm(filled.target - filled.origin), view)
        distance = np.linalg.norm(filled.origin - filled.target)
        half_w, half_h = 0.2 / distance / tan_x, 0.15 / distance / tan_y  # image fractions, on axis
        assert min(half_w, half_h) == pytest.approx(1.06, rel=1e-6) and max(half_w, half_h) > 1.0

    shot = small_shot(camera={"aperture": 0.005, "focus_distance": 0.8})
    d = scene_dict(
        shot, build_surface(shot.surface), first_frame(shot, build_surface(shot.surface), [], []), 0
    )
    assert d["sensor"]["type"] == "thinlens"
    assert d["sensor"]["aperture_radius"] == 0.005 and d["sensor"]["focus_distance"] == 0.8


@pytest.mark.parametrize(
    ("light", "expect"),
    [
        ({"type": "studio"}, {"window": "rectangle", "sky": "constant"}),
        ({"type": "constant"}, {"sky": "constant"}),
        ({"type": "sunsky", "sun_direction": (0.3, -0.8, 0.5)}, {"sky": "sunsky"}),
        ({"type": "sunsky", "fill": 0.3}, {"sky": "sunsky", "window": "rectangle"}),
    ],
)
def test_lights_from_the_shot(render_variant, light, expect):
    from pipeline.render.scene import scene_dict

    shot = small_shot(light=light)
    surface = build_surface(shot.surface)
    d = scene_dict(shot, surface, first_frame(shot, surface, [], []), 0)
    found = {k: d[k]["type"] for k in ("window", "sky") if k in d}
    assert found == expect
    if light["type"] == "sunsky" and "sun_direction" not in light:
        # Time and place: the sky is turned so the noon sun (Mitsuba's local +x) lights a
        # south-facing wall, i.e. comes from world -y, in front of the surface.
        noon = transform_point(d["sky"]["to_world"], [1.0, 0.0, 0.0])
        np.testing.assert_allclose(noon, [0.0, -1.0, 0.0], atol=1e-9)
    if "window" in expect:
        assert d["window"]["emitter"]["type"] == "area"
    # The droplet-aware integrator by default (black droplets under a sun otherwise), `path` on request.
    assert d["integrator"]["type"] == "droplet_path"
    plain = small_shot(light=light, render={"transparent_shadows": False})
    assert scene_dict(plain, surface, first_frame(plain, surface, [], []), 0)["integrator"]["type"] == "path"


def test_studio_shadow_rays_all_go_to_the_window_and_bsdf_sampling_finds_the_sky(render_variant):
    """Mitsuba picks a shadow ray's light in proportion to `sampling_weight` (1 each by default,
    which sent half of them to the dim sky, sampled uniformly over the sphere): the window takes
    them all, the sky is reached by BSDF sampling alone (MIS weight 1 there: unbiased, and the
    image tests' references, made with equal weights, still pass). A window that gives no light
    leaves the sky its weight, so there is a light to pick."""
    import mitsuba as mi

    from pipeline.render.camera import camera_placement
    from pipeline.render.lights import STUDIO_WINDOW_RADIANCE, window_centre
    from pipeline.render.scene import scene_dict

    shot = small_shot(light={"type": "studio"})
    surface = build_surface(shot.surface)
    d = scene_dict(shot, surface, first_frame(shot, surface, [], []), 0)
    target = camera_placement(shot).target
    distance2 = float(np.sum((window_centre(shot, camera_placement(shot)) - target) ** 2))
    window = STUDIO_WINDOW_RADIANCE * shot.light.radiance * np.prod(shot.light.window_size) / distance2
    assert d["window"]["emitter"]["sampling_weight"] == pytest.approx(window)
    assert d["sky"]["sampling_weight"] == 0.0
    scene = mi.load_dict(d)
    pdfs = [float(np.asarray(scene.pdf_emitter(i)).ravel()[0]) for i in range(len(scene.emitters()))]
    assert sorted(pdfs) == [0.0, 1.0]

    dark = small_shot(light={"type": "studio", "radiance": 0.0})
    d = scene_dict(dark, surface, first_frame(dark, surface, [], []), 0)
    assert d["sky"]["sampling_weight"] == pytest.approx(math.pi * dark.light.environment)
    mi.load_dict(d)


# --- what Mitsuba sees -------------------------------------------------------------------------


def analytic_surface(shot: Shot, rows: int = 48, cols: int = 48, flip: bool = False) -> Surface:
    """A smooth height field that is asymmetric in both u and v (slopes up to ~20 degrees)."""
    w, h = shot.surface.size
    v = 1.0 - (np.arange(rows) + 0.5) / rows
    u = (np.arange(cols) + 0.5) / cols
    uu, vv = np.meshgrid(u, v)
    height = (
        0.006 * np.sin(2 * np.pi * 1.3 * uu + 0.4) + 0.02 * (vv - 0.2) ** 2 + 0.003 * np.sin(2 * np.pi * vv)
    )
    normals = tangent_normals(height, (w, h))
    encoded = encode_normals(normals)
    if flip:  # the bug the test guards against: map rows not flipped on the way in
        encoded = encoded[::-1]
    albedo = np.full((rows, cols, 3), 0.5, np.float32)
    return Surface(
        albedo=albedo, height=height, normal_map=encoded, normals=decode_normals(encode_normals(normals))
    )


def shading_normal_error(shot: Shot, surface: Surface, reference: Surface) -> float:
    """Median angle (degrees) between Mitsuba's sh_normal and the simulation's normal at the
    pixel's uv, over pixels well inside the surface."""
    import mitsuba as mi

    from pipeline.render.scene import scene_dict

    d = scene_dict(shot, surface, first_frame(shot, surface, [], []), 0)
    d["integrator"] = {"type": "aov", "aovs": "uv:uv,n:sh_normal"}
    # A box filter keeps each pixel's uv and normal the average over that pixel only.
    d["sensor"]["film"]["rfilter"] = {"type": "box"}
    img = np.array(mi.render(mi.load_dict(d), spp=16, seed=3))
    uv, n = img[..., -5:-3], img[..., -3:]
    inside = np.all((uv > 0.06) & (uv < 0.94), axis=-1)
    assert inside.sum() > 400
    ts = sample_normals_numpy(
        reference.normals, uv[inside, 0].astype(np.float64), uv[inside, 1].astype(np.float64)
    )
    x_axis, v_axis, normal = (np.asarray(a) for a in surface_frame(shot.surface.tilt))
    world = ts[:, :1] * x_axis + ts[:, 1:2] * v_axis + ts[:, 2:] * normal
    got = n[inside] / np.linalg.norm(n[inside], axis=-1, keepdims=True)
    return float(np.median(np.degrees(np.arccos(np.clip(np.sum(got * world, axis=-1), -1, 1)))))


@pytest.mark.parametrize("tilt", [90.0, 30.0])
def test_render_sees_the_simulations_normals(render_variant, tilt):
    shot = small_shot(surface={"tilt": tilt})
    good = analytic_surface(shot)
    # Tolerance: normals vary within a pixel footprint (~0.2 deg here) and are stored as float32.
    assert shading_normal_error(shot, good, good) < 0.5
    # The same comparison rejects a normal map whose rows reach Mitsuba unflipped.
    assert shading_normal_error(shot, analytic_surface(shot, flip=True), good) > 3.0


def write_sim(tmp: Path, shot: Shot, frames: list[dict], wetness: np.ndarray) -> ShotPaths:
    paths = ShotPaths(tmp)
    write_surface_maps(paths, build_surface(shot.surface).maps())
    for f, table in enumerate(frames, start=1):
        write_droplets(paths.droplets(f), **table)
        write_trail(paths.trail(f), wetness)
    return paths


def in_memory_hit(kernel: dict) -> bool:
    """A kernel reused from this process's cache: drjit reports disk-cache loads as cache_hit
    too (with cache_disk), and those were generated anew, so they count as compilations."""
    return bool(kernel["cache_hit"]) and not kernel["cache_disk"]


@pytest.mark.parametrize("geometry", ["spheres", "mesh", "caps"])
def test_nothing_recompiles_after_the_first_frame(render_variant, tmp_path, geometry):
    import drjit as dr

    from pipeline.render.loop import ShotRenderer

    if not render_variant.startswith(("llvm", "cuda")):
        pytest.skip("kernel history exists only in the JIT variants")
    shot = small_shot(render={"resolution": [64, 36], "spp": 4, "droplet_geometry": geometry})
    # Droplets come and go: 3, then 1, then 4, then 0 on the surface (the pool holds 4).
    tables = [
        droplet_table([[0.3, 0.6], [0.5, 0.5], [0.7, 0.4]], [0.003] * 3, shot),
        droplet_table([[0.5, 0.45]], [0.004], shot),
        droplet_table(
            [[0.2, 0.2], [0.4, 0.3], [0.6, 0.35], [0.8, 0.3], [0.5, 0.9]],
            [0.003] * 5,
            shot,
            alive=[1, 1, 1, 1, 0],
        ),
        droplet_table([[0.5, 0.5]], [0.003], shot, alive=[0]),
    ]
    wet = np.zeros((64, 64), np.float32)
    wet[:, 20:30] = 1.0
    paths = write_sim(tmp_path, shot, tables, wet)
    renderer = ShotRenderer(shot, paths, [1, 2, 3, 4], render_variant)
    assert renderer.pool_size == 4
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        renderer.render_frame(1)
        dr.kernel_history()  # clear: frame 1 may compile
        for frame in (2, 3, 4):
            renderer.render_frame(frame)
            launched = dr.kernel_history([dr.KernelType.JIT])
            assert launched, "no kernel ran"
            assert all(in_memory_hit(k) for k in launched), f"frame {frame} compiled or loaded a new kernel"
        # The detector works: baking a new constant (the shadow rays' eta, a Python float the
        # integrator writes into the kernel) recompiles, and the same check sees it.
        renderer.scene.integrator().eta = 1.41
        renderer.render_frame(4)
        assert not all(in_memory_hit(k) for k in dr.kernel_history([dr.KernelType.JIT]))
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)


def render_single(
    shot: Shot, surface: Surface, uv, radius, wetness=None, spp: int = 32, seed: int = 5
) -> np.ndarray:
    import mitsuba as mi

    from pipeline.render.scene import load_scene, scene_dict

    first = first_frame(shot, surface, uv, radius, wetness)
    scene = load_scene(scene_dict(shot, surface, first, len(first.radii)))
    return np.array(mi.render(scene, spp=spp, seed=seed))[..., :3]


def refraction_change(ior: float) -> tuple[float, float]:
    """How much one large cap changes the pixels under it and far from it, in units of the
    Monte Carlo noise there (the same frame without the drop, rendered with another seed)."""
    shot = small_shot(droplets={"ior": ior, "contact_angle": 80.0})
    surface = build_surface(shot.surface)
    with_drop = render_single(shot, surface, [[0.5, 0.5]], [0.02])
    without = render_single(shot, surface, [], [])
    reseeded = render_single(shot, surface, [], [], seed=6)
    h, w = with_drop.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]
    # The cap (radius 0.02 m of a 0.2 m wall filling ~0.94 of the frame height) spans ~5 px.
    r = np.hypot(xx - w / 2 + 0.5, yy - h / 2 + 0.5)
    under, far = r < 3.5, r > 12
    change = np.abs(with_drop - without).mean(axis=-1)
    noise = np.abs(reseeded - without).mean(axis=-1)
    return float(change[under].mean() / noise[under].mean()), float(change[far].mean() / noise[far].mean())


def test_a_droplet_refracts_the_surface_behind_it(render_variant):
    under, far = refraction_change(1.333)
    # Under the cap the change is several times the noise; far away the same seed gives the
    # same samples, so only light the drop redirects changes anything (well under the noise).
    # (Box film filter: each pixel keeps its own samples' noise, about 2.4 here; 3.6 under a gaussian.)
    assert under > 2.0 and far < 0.3
    # An index-matched drop (ior ~ air) bends nothing: the same check must see only noise.
    under_matched, _ = refraction_change(1.0003)
    assert under_matched < 1.5


def wet_stripe_ratios(trail: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A fully wet stripe (u in [0.25, 0.75]) over flat plaster under the window, rendered wet and
    dry with the given [trail] keys: (wet / dry brightness per pixel over the surface's rows,
    columns on the stripe, columns off it)."""
    shot = small_shot(surface={"texture": "flat", "resolution": 32}, trail={"wet_darkening": 0.0, **trail})
    surface = build_surface(shot.surface)
    wet = np.zeros((64, 64), np.float32)
    wet[:, 16:48] = 1.0  # u in [0.25, 0.75]
    wet_img = render_single(shot, surface, [], [], wetness=wet).mean(axis=-1)
    dry_img = render_single(shot, surface, [], []).mean(axis=-1)
    h, w = wet_img.shape
    # The surface spans ~0.94 of the frame height, centred: columns of u in [0.3, 0.7] and off it.
    half = 0.94 * h / 2
    cols = (np.arange(w) + 0.5 - w / 2) / (2 * half) + 0.5
    rows = slice(int(h / 2 - 0.8 * half), int(h / 2 + 0.8 * half))
    on = (cols > 0.3) & (cols < 0.7)
    off = ((cols > 0.06) & (cols < 0.2)) | ((cols > 0.8) & (cols < 0.94))
    return wet_img[rows] / np.maximum(dry_img[rows], 1e-6), on, off


def gloss_ratio(wet_roughness: float, dry_roughness: float) -> float:
    """Brightness of a wet stripe under the window relative to the same pixels dry, divided by
    the same ratio for pixels off the stripe (flat plaster, no wet darkening)."""
    ratio, on, off = wet_stripe_ratios({"wet_roughness": wet_roughness, "dry_roughness": dry_roughness})
    return float(ratio[:, on].mean() / ratio[:, off].mean())


def test_the_trail_is_glossier(render_variant):
    # Wet = smoother: the window's reflection concentrates in the stripe, brightening it.
    assert gloss_ratio(0.05, 0.6) > 1.1
    # Roughness swapped (the trail rougher than the dry wall): the check must fail.
    assert gloss_ratio(0.6, 0.05) < 1.0


def test_merged_mesh_pool_places_droplets_like_the_spheres(render_variant):
    import mitsuba as mi

    from pipeline.render.geometries import geometry_for
    from pipeline.render.geometries.base import DROPS_MESH_ID, PARK_RADIUS, park_centre
    from pipeline.render.geometries.mesh import unit_sphere
    from pipeline.render.scene import scene_dict

    shot = small_shot(render={"droplet_geometry": "mesh"})
    surface = build_surface(shot.surface)
    first = first_frame(shot, surface, [[0.3, 0.6], [0.7, 0.4]], [0.01, 0.006])
    d = scene_dict(shot, surface, first, pool_size=3)
    assert not any(k.startswith("drop0") for k in d)
    mesh = d[DROPS_MESH_ID]
    verts = np.array(mi.traverse(mesh)["vertex_positions"]).reshape(3, len(unit_sphere()[0]), 3)
    for i in range(2):  # every vertex of droplet i lies on its sphere
        np.testing.assert_allclose(
            np.linalg.norm(verts[i] - first.centres[i], axis=-1), first.radii[i], rtol=1e-5
        )
    np.testing.assert_allclose(np.linalg.norm(verts[2] - park_centre(shot), axis=-1), PARK_RADIUS, rtol=1e-3)
    # auto: the caps (shaped by the simulation's state, tests/render/test_shapes.py) at any size.
    auto = small_shot()
    assert geometry_for(auto).name == "caps"

    # Both pools render the same droplet alike (the mesh's facets are sub-pixel here) ...
    assert pool_mismatch("mesh", 1.0) < 0.35  # flat facets: ~0.24 here
    # ... and the same check rejects a mesh droplet of the wrong size.
    assert pool_mismatch("mesh", 0.7) > 0.5


def pool_mismatch(geometry: str, radius_scale: float) -> float:
    """Mean |image - sphere image| near one large cap, relative to what the cap changes there."""
    shots = {
        g: small_shot(render={"droplet_geometry": g}, droplets={"contact_angle": 80.0})
        for g in ("spheres", geometry)
    }
    surface = build_surface(shots["spheres"].surface)
    spheres = render_single(shots["spheres"], surface, [[0.5, 0.5]], [0.02], spp=64)
    other = render_single(shots[geometry], surface, [[0.5, 0.5]], [0.02 * radius_scale], spp=64)
    without = render_single(shots["spheres"], surface, [], [], spp=64)
    h, w = spheres.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]
    near = np.hypot(xx - w / 2 + 0.5, yy - h / 2 + 0.5) < 6
    return float(np.abs(other - spheres)[near].mean() / np.abs(spheres - without)[near].mean())


def sunlit_drop_brightness(transparent_shadows: bool) -> float:
    """Mean brightness under one cap relative to the sunlit plaster around it."""
    shot = small_shot(
        surface={"texture": "flat", "resolution": 32},
        light={"type": "sunsky", "sun_direction": (0.0, -0.6, 0.8)},
        render={"transparent_shadows": transparent_shadows},
        droplets={"contact_angle": 60.0},
        trail={"wet_darkening": 0.0},
    )
    img = render_single(shot, build_surface(shot.surface), [[0.5, 0.5]], [0.015], spp=64).mean(axis=-1)
    h, w = img.shape
    yy, xx = np.mgrid[0:h, 0:w]
    r = np.hypot(xx - w / 2 + 0.5, yy - h / 2 + 0.5)
    return float(img[r < 2.5].mean() / img[(r > 8) & (r < 14)].mean())


def test_sunlit_droplets_are_not_black(render_variant):
    if render_variant.startswith("scalar"):
        pytest.skip("the scalar fallback uses Mitsuba's path integrator")
    # Transparent shadows: sunlight reaches the plaster under the drop (about 2/3 as bright
    # here, the rest lost to Fresnel reflection and refraction of the view).
    assert sunlit_drop_brightness(True) > 0.5
    # Mitsuba's `path` (glass blocks shadow rays): the same check sees the black drop.
    assert sunlit_drop_brightness(False) < 0.4


def coat_sharpness(wet_coat: float) -> float:
    """How much a fully wet stripe under the window outshines the same pixels dry, over the same
    ratio off the stripe, with roughness and colour the same wet and dry: only the coat differs."""
    ratio, on, off = wet_stripe_ratios({"wet_roughness": 0.6, "dry_roughness": 0.6, "wet_coat": wet_coat})
    # The sharp coat concentrates the window's reflection: the brightest wet pixels gain most.
    return float(np.percentile(ratio[:, on], 95) / ratio[:, off].mean())


def test_the_wet_coat_reflects_the_window_sharply(render_variant):
    from pipeline.render.scene import scene_dict

    shot = small_shot(trail={"wet_coat": 0.5})
    surface = build_surface(shot.surface)
    wet = np.full((64, 64), 0.5, np.float32)
    principled = scene_dict(shot, surface, first_frame(shot, surface, [], [], wet), 0)["surface"]["bsdf"]["bsdf"]
    coat = texture_values(principled["clearcoat"], np.random.default_rng(1).random((20, 2)), 1)
    np.testing.assert_allclose(coat, 0.25, atol=1e-6)  # wet_coat * W
    off = small_shot(trail={"wet_coat": 0.0})
    plain = scene_dict(off, surface, first_frame(off, surface, [], [], wet), 0)["surface"]["bsdf"]["bsdf"]
    assert "clearcoat" not in plain
    # Same roughness wet and dry: with the coat the wet stripe shows the window, without it not.
    assert coat_sharpness(1.0) > 1.3
    assert coat_sharpness(0.0) < 1.1


def test_a_surface_rough_everywhere_samples_its_specular_lobe_less_for_less_noise(render_variant):
    """The principled BSDF's main specular lobe is sampled a twentieth as often where the material
    is rough dry and wet (scene.main_specular_sampling_rate): the frame's mean stays (unbiased) and
    its noise falls. A smooth texel or a glossy wet trail keeps Mitsuba's rate."""
    import dataclasses

    import mitsuba as mi

    from pipeline.render.frame import wet_material
    from pipeline.render.scene import BROAD_SPECULAR_SAMPLING_RATE, main_specular_sampling_rate, scene_dict

    shot = small_shot(trail={"dry_roughness": 0.7, "wet_roughness": 0.7, "wet_coat": 0.15})
    surface = build_surface(shot.surface)
    material = wet_material(shot, surface)
    assert main_specular_sampling_rate(material) == BROAD_SPECULAR_SAMPLING_RATE
    assert main_specular_sampling_rate(dataclasses.replace(material, wet_roughness=0.05)) == 1.0
    rough_map = np.full((8, 8), 0.8, np.float32)
    assert main_specular_sampling_rate(dataclasses.replace(material, dry_roughness=rough_map)) < 1.0
    rough_map[3, 4] = 0.3
    assert main_specular_sampling_rate(dataclasses.replace(material, dry_roughness=rough_map)) == 1.0

    wet = np.zeros((64, 64), np.float32)
    wet[:, 24:40] = 1.0
    frames = {}
    for rate in (1.0, BROAD_SPECULAR_SAMPLING_RATE):
        d = scene_dict(shot, surface, first_frame(shot, surface, [], [], wet), 0)  # a dict loads once
        principled = d["surface"]["bsdf"]["bsdf"]
        assert principled["main_specular_sampling_rate"] == BROAD_SPECULAR_SAMPLING_RATE
        principled["main_specular_sampling_rate"] = rate
        scene = mi.load_dict(d)
        frames[rate] = np.stack([np.array(mi.render(scene, spp=8, seed=s))[..., :3] for s in range(8)])
    even, less = frames[1.0], frames[BROAD_SPECULAR_SAMPLING_RATE]
    var_even, var_less = even.var(0, ddof=1), less.var(0, ddof=1)
    # The whole frame's mean: the same within 4 standard errors of the difference.
    diff = less.mean() - even.mean()
    se = math.sqrt((var_even.sum() + var_less.sum()) / len(even)) / var_even.size
    assert abs(diff) < 4 * se, (diff, se)
    assert var_less.mean() < 0.9 * var_even.mean(), (var_less.mean(), var_even.mean())
