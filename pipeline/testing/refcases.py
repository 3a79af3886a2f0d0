"""The image-comparison cases: small scenes with stored high-spp references (testing.md).

Each case is a tiny shot plus hand-placed droplets and trail (or a frame of a shipped shot),
rendered through the production scene builder (`scene.scene_dict`). References come from
`droplets refs --update`: a high-spp render through Mitsuba's `moment` integrator, stored as the
mean (`<case>_ref.exr`, linear Rec.709 RGB) and the per-sample variance (`<case>_var.exr`, XYZ).
Mutations are deliberate changes a comparison must reject (droplet IOR, inverted roughness,
flipped normal map, a moved droplet, a shifted trail).
"""

from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import Shot, load_shot, parse_shot
from ..geometry import droplet_mass, surface_frame, surface_point
from ..io.images import read_exr, write_exr, write_png
from ..io.simframes import SurfaceMaps
from ..sim.surface import build_surface
from .checkout import checkout_root, reference_dir, scenes_dir
from .imagecompare import DEFAULT_THRESHOLDS, Thresholds, to_xyz

# References average this many samples per pixel, rendered in passes of REFERENCE_PASS_SPP
# (one wavefront of 64x36x1024 lanes fits comfortably in memory). At about 20x the test's spp
# the reference's own noise widens the test's z-scores by under 3 %.
REFERENCE_SPP = 16384
REFERENCE_PASS_SPP = 1024
TEST_SEED = 1
OTHER_SEED = 2
LLVM = "llvm_ad_rgb"
SCALAR = "scalar_rgb"


@dataclass(frozen=True)
class CaseScene:
    """Everything a case renders: the shot, its surface maps, one frame's droplets and wetness."""

    shot: Shot
    surface: SurfaceMaps
    droplets: dict[str, np.ndarray]
    wetness: np.ndarray


@dataclass(frozen=True)
class Case:
    name: str
    what: str
    build: Callable[[], CaseScene]
    variant: str = LLVM
    """Variant of the test render; references are always rendered with llvm."""
    thresholds: Thresholds = DEFAULT_THRESHOLDS


# --- building blocks ---------------------------------------------------------------------------

BASE = {
    "shot": {"name": "case", "frames": 1, "seed": 0},
    "surface": {"texture": "brick", "size": [0.16, 0.09], "tilt": 90, "bump_height": 0.0},
    "droplets": {"count": 0, "contact_angle": 70},
    "trail": {"resolution": 128},
    # The z-test assumes independent samples (a stratified or low-discrepancy sampler's error is
    # not the per-sample variance over sqrt(spp)): every case names the sampler, whatever the default.
    "render": {"resolution": [64, 36], "max_depth": 12, "sampler": "independent"},
}


def case_shot(**sections: dict) -> Shot:
    data = {k: dict(v) for k, v in BASE.items()}
    for section, values in sections.items():
        data[section] = {**data.get(section, {}), **values}
    return parse_shot(data, "<case>")


def place_droplets(shot: Shot, uv: list[tuple[float, float]], radius: list[float]) -> dict[str, np.ndarray]:
    """A droplet table (model.md section 7) for droplets at rest at the given uv and contact radii."""
    uv_arr = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    a = np.asarray(radius, dtype=np.float64)
    n = len(a)
    return {
        "id": np.arange(n, dtype=np.int64), "uv": uv_arr, "position": surface_point(shot.surface, uv_arr),
        "velocity": np.zeros((n, 3)),
        "radius": a, "mass": droplet_mass(a, shot.droplets.contact_angle), "alive": np.ones(n, dtype=bool),
    }


def dry(shot: Shot) -> np.ndarray:
    from ..sim.trail import trail_shape

    return np.zeros(trail_shape(shot.surface.size, shot.trail.resolution), dtype=np.float32)


def scene_of(shot: Shot, droplets: dict | None = None, wetness: np.ndarray | None = None) -> CaseScene:
    return CaseScene(
        shot=shot,
        surface=build_surface(shot.surface, seed=shot.shot.seed).maps(),
        droplets=droplets if droplets is not None else place_droplets(shot, [], []),
        wetness=wetness if wetness is not None else dry(shot),
    )


# --- the cases ---------------------------------------------------------------------------------


def flat_textured() -> CaseScene:
    return scene_of(case_shot())


def brick_normals() -> CaseScene:
    """The brick normal map under a grazing strip light from above: relief shows as shading.

    (The default window, large and near the view axis, lights slopes up and down alike, so a
    normal map with its green channel flipped would look almost the same under it.)"""
    return scene_of(case_shot(
        surface={"bump_height": 0.003},
        light={"window_size": [0.3, 0.1], "window_position": [0.0, -0.06, 0.3]},
    ))


def droplet_flat() -> CaseScene:
    shot = case_shot()
    return scene_of(shot, place_droplets(shot, [(0.5, 0.5)], [0.02]))


def droplet_brick() -> CaseScene:
    shot = case_shot(surface={"bump_height": 0.003})
    return scene_of(shot, place_droplets(shot, [(0.42, 0.55)], [0.017]))


def trail_streaks() -> CaseScene:
    """Three vertical wet streaks over a dry, lightly bumped brick surface.

    A small window behind the camera puts its mirror image in the middle of the frame: glossy
    streaks show it sharply, the dry surface as a dim blur. (A window larger than the view
    reflects everywhere alike, and then gloss changes little.)"""
    shot = case_shot(
        surface={"bump_height": 0.001},
        trail={"wet_roughness": 0.03, "dry_roughness": 0.7},
        light={"window_size": [0.1, 0.07], "window_position": [0.0, -0.36, 0.03], "radiance": 3.0},
    )
    wetness = dry(shot)
    cols = wetness.shape[1]
    for centre in (0.25, 0.5, 0.75):
        lo, hi = int((centre - 0.06) * cols), int((centre + 0.06) * cols)
        wetness[:, lo:hi] = 1.0
    return scene_of(shot, wetness=wetness)


def shipped_frame() -> CaseScene:
    """Frame 24 of the shipped default shot: dozens of droplets and their trails."""
    from ..sim.stage import make_simulation

    shot = load_shot(scenes_dir() / "default.toml").with_overrides("render", resolution=(48, 48), sampler="independent")
    surface = build_surface(shot.surface, seed=shot.shot.seed)
    sim = make_simulation(shot, surface)
    for _ in range(23):
        sim.step_frame()
    return CaseScene(shot=shot, surface=surface.maps(), droplets=sim.frame_arrays(), wetness=sim.wetness.copy())


def thinlens_defocus() -> CaseScene:
    """The droplet on brick through a lens focused well in front of the wall."""
    base = droplet_brick()
    shot = base.shot.with_overrides("camera", position=(0.0, -0.24, 0.0), aperture=0.006, focus_distance=0.12)
    return dataclasses.replace(base, shot=shot)


def plain_path_droplet() -> CaseScene:
    """The droplet on a flat surface with Mitsuba's own `path` integrator (what scalar can run fast)."""
    base = droplet_flat()
    return dataclasses.replace(base, shot=base.shot.with_overrides("render", transparent_shadows=False))


def shaped_drop() -> CaseScene:
    """A sliding drop drawn from its shape state: lengthened along its heading (down the wall),
    narrower at the rear, on the brick normal map."""
    shot = case_shot(surface={"bump_height": 0.002}, render={"droplet_geometry": "caps"})
    drops = place_droplets(shot, [(0.5, 0.5)], [0.012])
    down = -np.asarray(surface_frame(shot.surface.tilt)[1])
    drops.update(elongation=np.array([1.8]), heading=down[None, :], parent=np.array([-1]))
    return scene_of(shot, drops)


def wet_coat() -> CaseScene:
    """Wet streaks whose roughness equals the dry surface's: only the clear coat tells them apart."""
    base = trail_streaks()
    shot = base.shot.with_overrides("trail", wet_roughness=0.7, dry_roughness=0.7, wet_coat=1.0)
    return dataclasses.replace(base, shot=shot)


def pbr_input() -> CaseScene:
    """A texture set as artists get it: base colour plus a DirectX-convention normal map of
    ridges sloping up the wall, under the grazing strip light of `brick_normals`."""
    # The images are made here, the same every time (a case ships no binary inputs).
    folder = Path(tempfile.gettempdir()) / "droplets-pbr-case"
    folder.mkdir(exist_ok=True)
    rows, cols = 64, 96
    v = (np.arange(rows) + 0.5) / rows
    slope = 0.6 * np.sin(2 * np.pi * 3 * v)[:, None] * np.ones((1, cols))
    n = np.stack([np.zeros_like(slope), slope, np.ones_like(slope)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    encoded = (n + 1) / 2
    encoded[..., 1] = 1 - encoded[..., 1]  # DirectX: green points down
    write_png(folder / "normal_dx.png", np.round(encoded * 255).astype(np.uint8))
    write_png(folder / "base.png", np.full((rows, cols, 3), 170, np.uint8))
    shot = case_shot(
        surface={
            "texture": "brick_wall", "base_color": str(folder / "base.png"),
            "normal_map": str(folder / "normal_dx.png"), "normal_convention": "directx",
        },
        light={"window_size": [0.3, 0.1], "window_position": [0.0, -0.06, 0.3]},
    )
    return scene_of(shot)


def procedural_brick() -> CaseScene:
    """The procedural brick wall (recessed mortar, varied bricks), seeded by the shot."""
    return scene_of(case_shot(
        shot={"seed": 3}, surface={"texture": "brick_wall", "bump_height": 0.004, "size": [0.32, 0.18]},
        light={"window_size": [0.3, 0.1], "window_position": [0.0, -0.1, 0.4]},
    ))


def split_backdrop(path: Path) -> Path:
    """A backplate with a warm (red) top half over a cool (blue) bottom half, brighter to the
    right: which way up a drop shows it is plain to see and to measure (tests/render/test_pane.py)."""
    rows, cols = 64, 96
    light = np.linspace(0.55, 1.0, cols)[None, :, None]
    top = np.array([0.95, 0.25, 0.1])[None, None, :]
    bottom = np.array([0.1, 0.25, 0.95])[None, None, :]
    image = np.where((np.arange(rows) < rows // 2)[:, None, None], top, bottom) * light
    path.parent.mkdir(parents=True, exist_ok=True)
    write_png(path, np.round(image * 255).astype(np.uint8))
    return path


def pane_background() -> CaseScene:
    """Window glass (a thin dielectric pane) in front of a backplate 3 m behind it, one big drop
    on the camera side showing the backplate upside down; a dim sky reflects in the glass."""
    # The image is made here, the same every time (a case ships no binary inputs).
    backdrop = split_backdrop(Path(tempfile.gettempdir()) / "droplets-pane-case" / "backdrop.png")
    shot = case_shot(
        surface={"texture": "flat", "material": "pane", "pane_ior": 1.5},
        droplets={"contact_angle": 60},
        background={"image": str(backdrop), "distance": 3.0},
        light={"type": "constant", "radiance": 0.3},
    )
    return scene_of(shot, place_droplets(shot, [(0.5, 0.5)], [0.02]))


CASES: dict[str, Case] = {
    case.name: case
    for case in (
        Case("flat_textured", "flat diffuse-textured surface, default light", flat_textured),
        Case("brick_normals", "brick normal map, no droplets", brick_normals),
        Case("droplet_flat", "one droplet refracting a flat textured surface", droplet_flat),
        Case("droplet_brick", "one droplet on the brick normal map", droplet_brick),
        Case("trail", "wet gloss streaks over a dry surface", trail_streaks),
        Case("shipped_frame", "frame 24 of scenes/default.toml, many droplets", shipped_frame),
        Case("thinlens", "thin-lens defocus", thinlens_defocus),
        Case("shaped_drop", "an elongated sliding drop (caps geometry)", shaped_drop),
        Case("wet_coat", "wet streaks told apart by the clear coat alone", wet_coat),
        Case("pbr_input", "base colour + DirectX normal map texture set", pbr_input),
        Case("procedural_brick", "procedural brick wall, recessed mortar", procedural_brick),
        Case("pane_background", "glass pane before a backplate, one drop inverting it", pane_background),
        Case(
            "scalar_fallback",
            "scalar_rgb test render against an llvm reference",
            plain_path_droplet,
            variant=SCALAR,
            # scalar_rgb runs one sample at a time, ~30x slower than llvm here: a quarter of the
            # usual sample budget keeps the case to seconds; the z-test accounts for the spp.
            thresholds=DEFAULT_THRESHOLDS.override(sample_budget=5e5),
        ),
    )
}


# --- the deliberate changes that must be rejected ------------------------------------------------


def _ior_1_5(s: CaseScene) -> CaseScene:
    return dataclasses.replace(s, shot=s.shot.with_overrides("droplets", ior=1.5))


def _roughness_inverted(s: CaseScene) -> CaseScene:
    t = s.shot.trail
    return dataclasses.replace(
        s, shot=s.shot.with_overrides("trail", wet_roughness=t.dry_roughness, dry_roughness=t.wet_roughness)
    )


def _normals_green_flipped(s: CaseScene) -> CaseScene:
    flipped = s.surface.normal_map.copy()
    flipped[..., 1] = 1.0 - flipped[..., 1]
    return dataclasses.replace(s, surface=dataclasses.replace(s.surface, normal_map=flipped))


def _droplet_moved_by_its_radius(s: CaseScene) -> CaseScene:
    moved = {k: v.copy() for k, v in s.droplets.items()}
    x_axis = np.asarray(surface_frame(s.shot.surface.tilt)[0])
    moved["position"][0] += moved["radius"][0] * x_axis
    moved["uv"][0, 0] += moved["radius"][0] / s.shot.surface.size[0]
    return dataclasses.replace(s, droplets=moved)


def _trail_shifted(s: CaseScene) -> CaseScene:
    return dataclasses.replace(s, wetness=np.roll(s.wetness, 3, axis=1))


def _elongated_across(s: CaseScene) -> CaseScene:
    drops = {k: v.copy() for k, v in s.droplets.items()}
    drops["heading"] = np.asarray(surface_frame(s.shot.surface.tilt)[0])[None, :]
    return dataclasses.replace(s, droplets=drops)


def _coat_off(s: CaseScene) -> CaseScene:
    return dataclasses.replace(s, shot=s.shot.with_overrides("trail", wet_coat=0.0))


def _convention_flipped(s: CaseScene) -> CaseScene:
    shot = s.shot.with_overrides("surface", normal_convention="opengl")
    return dataclasses.replace(s, shot=shot, surface=build_surface(shot.surface, seed=shot.shot.seed).maps())


def _other_bricks(s: CaseScene) -> CaseScene:
    shot = s.shot.with_overrides("shot", seed=4)
    return dataclasses.replace(s, shot=shot, surface=build_surface(shot.surface, seed=4).maps())


def _pane_ior_1_9(s: CaseScene) -> CaseScene:
    return dataclasses.replace(s, shot=s.shot.with_overrides("surface", pane_ior=1.9))


MUTATIONS: dict[str, tuple[str, Callable[[CaseScene], CaseScene]]] = {
    "pane_ior_changed": ("pane_background", _pane_ior_1_9),
    "elongation_across_the_heading": ("shaped_drop", _elongated_across),
    "coat_off": ("wet_coat", _coat_off),
    "green_convention_flipped": ("pbr_input", _convention_flipped),
    "procedural_seed_changed": ("procedural_brick", _other_bricks),
    "ior_1.333_to_1.5": ("droplet_flat", _ior_1_5),
    "roughness_inverted": ("trail", _roughness_inverted),
    "normal_map_green_flipped": ("brick_normals", _normals_green_flipped),
    "droplet_moved_by_radius": ("droplet_flat", _droplet_moved_by_its_radius),
    "trail_shifted_3_texels": ("trail", _trail_shifted),
}


# --- rendering ---------------------------------------------------------------------------------


def render_case(
    scene: CaseScene, spp: int, seed: int, variant: str = LLVM, moments: bool = False
) -> tuple[np.ndarray, np.ndarray | None]:
    """Render a case: linear RGB (H, W, 3), and with `moments` the per-sample XYZ variance.

    The film uses a box filter so each pixel averages only its own samples: the variance the
    moment integrator reports is then exactly the per-sample variance the z-test needs.
    """
    import mitsuba as mi

    from ..render.frame import frame_data
    from ..render.scene import load_scene, scene_dict

    if scene.shot.render.sampler != "independent":
        raise ValueError(f"image cases render with the independent sampler (the z-test's): {scene.shot.render.sampler}")
    mi.set_variant(variant)
    first = frame_data(scene.shot, scene.surface, scene.droplets, scene.wetness)
    desc = scene_dict(scene.shot, scene.surface, first, pool_size=len(first.radii), aovs=False)
    desc["sensor"]["film"].update(rfilter={"type": "box"}, pixel_format="rgb")
    if moments:
        desc["integrator"] = {"type": "moment", "nested": desc["integrator"]}
    loaded = load_scene(desc)
    image = np.array(mi.render(loaded, spp=spp, seed=seed), dtype=np.float64)
    if not moments:
        return image[..., :3], None
    # Channels: R G B, then the nested integrator's mean and second moment, both in XYZ.
    mean_xyz, second_xyz = image[..., 3:6], image[..., 6:9]
    return image[..., :3], np.maximum(second_xyz - mean_xyz * mean_xyz, 0.0)


def render_reference(case: Case, spp: int = REFERENCE_SPP) -> tuple[np.ndarray, np.ndarray]:
    """High-spp mean (RGB) and per-sample variance (XYZ), averaged over equal passes."""
    scene = case.build()
    passes = max(1, spp // REFERENCE_PASS_SPP)
    per_pass = spp // passes
    mean_rgb = 0.0
    mean_xyz = 0.0
    second = 0.0
    for k in range(passes):
        rgb, var = render_case(scene, per_pass, seed=1000 + k, variant=LLVM, moments=True)
        xyz_mean = to_xyz(rgb)
        mean_rgb = mean_rgb + rgb / passes
        mean_xyz = mean_xyz + xyz_mean / passes
        second = second + (var + xyz_mean * xyz_mean) / passes
    return np.asarray(mean_rgb), np.maximum(second - mean_xyz * mean_xyz, 0.0)


def reference_paths(name: str, folder: Path | None = None) -> tuple[Path, Path]:
    folder = reference_dir() if folder is None else folder
    return folder / f"{name}_ref.exr", folder / f"{name}_var.exr"


def write_reference(case: Case, folder: Path | None = None, spp: int = REFERENCE_SPP) -> tuple[Path, Path]:
    mean, var = render_reference(case, spp)
    ref_path, var_path = reference_paths(case.name, folder)
    attrs = {"case": case.name, "spp": int(spp), "what": case.what}
    # Half floats: 3 significant digits are far below the test noise, and keep the suite small.
    write_exr(ref_path, {"RGB": mean.astype(np.float16)}, attrs)
    write_exr(var_path, {"X": var[..., 0].astype(np.float16), "Y": var[..., 1].astype(np.float16),
                         "Z": var[..., 2].astype(np.float16)}, {**attrs, "meaning": "per-sample variance, CIE XYZ"})
    return ref_path, var_path


def read_reference(name: str, folder: Path | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """(mean RGB, variance XYZ, reference spp); FileNotFoundError when the case has none yet."""
    ref_path, var_path = reference_paths(name, folder)
    for path in (ref_path, var_path):
        if not path.is_file():
            raise FileNotFoundError(f"no reference {path}: generate it with `droplets refs --update {name}`")
    ref_channels, header = read_exr(ref_path)
    var_channels, _ = read_exr(var_path)
    var = np.stack([var_channels[c] for c in "XYZ"], axis=-1).astype(np.float64)
    return ref_channels["RGB"].astype(np.float64), var, int(header["spp"])


def bench_image_suite(cases: str | None = None) -> int:
    """`droplets bench tests`: run `pytest -m image` and print its wall time (aim: under 3 min);
    `cases`: a pytest -k expression choosing some of them."""
    import subprocess
    import sys
    import time

    root = checkout_root()
    started = time.perf_counter()
    select = ["-k", cases] if cases else []
    proc = subprocess.run([sys.executable, "-m", "pytest", "-m", "image", "-q", "-p", "no:cacheprovider", *select],
                          cwd=root)
    seconds = time.perf_counter() - started
    print(f"image-comparison suite: {seconds:.1f} s wall ({len(CASES)} cases, {len(MUTATIONS)} mutations), "
          f"pytest exit status {proc.returncode}")
    return proc.returncode


# `droplets bench tests --quick`: one reference case (it runs end to end; its wall time means nothing).
QUICK = {"cases": "test_render_matches_reference and flat_textured"}
