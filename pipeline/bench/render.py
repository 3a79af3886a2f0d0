"""`droplets bench render`: what the render stage costs, measured in one run on one scene.

1. Seconds per frame of the pipeline (read the simulation frame, update the scene in place,
   render, write the EXR) against a bare loop of `mi.render` on the already-built scene: the
   pipeline's overhead (targets: <= 1.5 at 4 spp, <= 1.10 at 64 spp), with the seconds per frame
   of each step beside it (`BENCH_RENDER_PARTS=overhead` stops after this table;
   `BENCH_RENDER_PARTS=curved` runs the curved part alone).
2. The same frames with the scene rebuilt by `mi.load_dict` every frame (target: the pipeline at
   least 2x faster).
3. Seconds per frame for 10 .. 10000 droplets at a fixed spp, as pool spheres and as one merged
   triangle mesh of low-poly spheres (its BVH is rebuilt every frame), then the caps (the
   default geometry) per tessellation lever; a window of many drops; a curved surface (the
   bottle) against the plane its chart unrolls to, the same drops on each (target: <= 1.2x).
All figures are ratios of times measured here, in this process, on the same machine.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from ..config import load_shot
from ..geometry import centre_depth, sphere_radius, surface_frame, surface_point
from ..io.simframes import ShotPaths

RESOLUTION = (320, 180)
SPP = 16
SPP_LEVELS = (4, 64)  # a preview and the shots' production sample count
# pipeline/bare per spp level: the fixed per-frame cost (read, update, write) weighs most at low spp.
PIPELINE_TARGET = {4: 1.5, 64: 1.10}
FRAMES = 6
DROPLET_COUNTS = tuple(
    int(c) for c in __import__("os").environ.get("BENCH_COUNTS", "10,100,1000,10000").split(",")
)


def _rss_mb() -> float:
    """Resident memory of this process in MB (Linux; 0 elsewhere)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError):
        return 0.0


def _timed(fn, repeats: int) -> float:
    """Mean seconds of fn() over `repeats` calls, after one warm-up call (compiles, caches)."""
    fn()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats


def _random_droplets(
    shot, count: int, rng: np.random.Generator, scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Sphere centres and radii of `count` droplets spread over the surface (shot's size range)."""
    normal = np.asarray(surface_frame(shot.surface.tilt)[2])
    a = scale * rng.uniform(*shot.droplets.radius, count)
    uv = rng.uniform(0.05, 0.95, (count, 2))
    pos = surface_point(shot.surface, uv)
    theta = shot.droplets.contact_angle
    return pos - centre_depth(a, theta)[:, None] * normal, sphere_radius(a, theta)


def _scaling(
    shot, surface, count: int, geometry: str, spp: int, same_cover: bool = False, tess=None,
    base_count: int = DROPLET_COUNTS[0],
) -> tuple[float, float]:
    """(seconds per frame: update + render, seconds to build the scene) for `count` droplets;
    `same_cover` shrinks them so they cover as much of the surface as `base_count` drops do."""
    rng = np.random.default_rng(1)
    scale = math.sqrt(base_count / count) if same_cover else 1.0
    frames = _drop_frames(shot, surface, count, rng, scale)
    return _scaled_frames(shot, surface, frames, count, geometry, spp, tess)


def _caps_plan(tess) -> dict | None:
    """A caps geometry plan forcing `tess` (a lever measured here); None: planned from the frame."""
    if tess is None:
        return None
    return {"tessellation": {"rings": tess.rings, "segments": tess.segments, "smooth": tess.smooth}}


def _scaled_frames(shot, surface, frames, count: int, geometry: str, spp: int, tess=None) -> tuple[float, float]:
    import mitsuba as mi

    from ..render.scene import load_scene, scene_dict
    from ..render.update import FrameUpdater

    start = time.perf_counter()
    shot = shot.with_overrides("render", droplet_geometry=geometry)
    scene = load_scene(scene_dict(shot, surface, frames[0], count, geometry_plan=_caps_plan(tess)))
    updater = FrameUpdater(shot, scene, count)

    def update(i: int) -> None:
        updater.update(frames[i % 3])

    build = time.perf_counter() - start
    counter = iter(range(10**9))

    def frame() -> None:
        update(next(counter))
        np.array(mi.render(scene, spp=spp, seed=1))

    return _timed(frame, 2), build


def _scaled_scene(shot, surface, frames, count: int, geometry: str = "caps", tess=None):
    """A loaded scene of `count` droplets and a per-frame step (update to the next of `frames`,
    render); `tess`: force the caps' tessellation (else chosen by the drops' on-screen size)."""
    import mitsuba as mi

    from ..render.scene import load_scene, scene_dict
    from ..render.update import FrameUpdater

    shot = shot.with_overrides("render", droplet_geometry=geometry)
    scene = load_scene(scene_dict(shot, surface, frames[0], count, geometry_plan=_caps_plan(tess)))
    updater = FrameUpdater(shot, scene, count)
    counter = iter(range(10**9))

    def step(spp: int) -> None:
        updater.update(frames[next(counter) % len(frames)])
        np.array(mi.render(scene, spp=spp, seed=1))

    return scene, updater, step


def _paired(steps, spp: int, repeats: int) -> list[float]:
    """Median seconds per step of each of `steps`, interleaved (one of each in turn, after a
    warm-up of each) so the machine's drifting load affects all alike."""
    for step in steps:
        step(spp)
    times: list[list[float]] = [[] for _ in steps]
    for _ in range(repeats):
        for i, step in enumerate(steps):
            start = time.perf_counter()
            step(spp)
            times[i].append(time.perf_counter() - start)
    return [float(np.median(t)) for t in times]


def _drop_frames(shot, surface, count: int, rng, scale: float = 1.0, radius=None) -> list:
    """Three frames of `count` sliding drops at random (elongation 1..2, any heading);
    `radius`: the contact radius range (default the shot's droplets.radius)."""
    from ..render.frame import FrameData

    if radius is not None:
        shot = shot.with_overrides("droplets", radius=tuple(radius))
    x_axis, v_axis, _ = (np.asarray(a) for a in surface_frame(shot.surface.tilt))
    frames = []
    for _ in range(3):
        centres, radii = _random_droplets(shot, count, rng, scale)
        turn = rng.uniform(0, 2 * np.pi, count)[:, None]
        frames.append(
            FrameData(
                centres, radii, np.zeros((64, 64), np.float32),
                elongation=rng.uniform(1.0, 2.0, count),
                heading=np.cos(turn) * x_axis + np.sin(turn) * v_axis,
            )
        )
    return frames


WINDOW_DROPS = 5000
WINDOW_RESOLUTION = (1280, 720)


def bench_window(
    shot_path: Path | None = None, count: int = WINDOW_DROPS, resolution=WINDOW_RESOLUTION, spp: int = SPP,
    repeats: int = 3,
) -> tuple[float, float]:
    """Many drops on a pane: a window shot (window_rain's pane) with `count` drops at random, sized like its
    rain (rain.radius), against the same frame with no drops (pool 0): (with, without) seconds
    per frame (update + render), interleaved medians."""
    import mitsuba as mi

    from ..render.geometries.caps import drop_pixels, scene_cap_tessellation
    from ..render.variants import choose_variant
    from ..sim.surface import build_surface
    from ..testing.checkout import scenes_dir

    shot_path = scenes_dir() / "window_rain.toml" if shot_path is None else shot_path
    mi.set_variant(choose_variant("auto"))
    shot = load_shot(shot_path).with_overrides("render", resolution=tuple(resolution))
    surface = build_surface(shot.surface, seed=shot.shot.seed).maps()
    rng = np.random.default_rng(2)
    drops = _drop_frames(shot, surface, count, rng, radius=shot.rain.radius)
    empty = _drop_frames(shot, surface, 0, rng)
    tess = scene_cap_tessellation(shot, drops[0])
    pixels = float(np.percentile(drop_pixels(shot, drops[0]), 90))
    steps = [_scaled_scene(shot, surface, f, n)[2] for f, n in ((drops, count), (empty, 0))]
    with_drops, without = _paired(steps, spp, repeats)
    print(
        f"  window ({shot.shot.name}'s pane), {resolution[0]}x{resolution[1]}, {spp} spp: {count} drops "
        f"(p90 {pixels:.1f} px across, caps {tess.rings}x{tess.segments} smooth) {with_drops:.3f} s/frame, "
        f"no drops {without:.3f} s/frame: {with_drops / without:.2f}x (target <= 2x)"
    )
    return with_drops, without


CURVED_DROPS = 300


def plane_like(shot):
    """The plane a curved shot's chart unrolls to: the same W x H, material, camera and render."""
    from ..config import Shot

    dumped = shot._read_keys(shot.model_dump(mode="python"))
    kind_keys = ("radius", "length")
    dumped["surface"] = {k: v for k, v in dumped["surface"].items() if k not in kind_keys}
    dumped["surface"].update(shape="plane", size=tuple(shot.surface.size))
    return Shot.model_validate(dumped)


def bench_curved(
    shot_path: Path | None = None, count: int = CURVED_DROPS, resolution=RESOLUTION, spp: int = SPP, repeats: int = 3,
) -> tuple[float, float]:
    """A curved surface against the plane its chart unrolls to (bottle.toml, its W x H), the same
    drops at the same uv on each: (cylinder, plane) seconds per frame (update + render),
    interleaved medians, and the mesh's triangles."""
    import mitsuba as mi

    from ..render.frame import frame_data
    from ..render.variants import choose_variant
    from ..sim.surface import build_surface
    from ..surfaces import surface_kind
    from ..testing.checkout import scenes_dir
    from ..testing.refcases import place_droplets

    shot_path = scenes_dir() / "bottle.toml" if shot_path is None else shot_path
    mi.set_variant(choose_variant("auto"))
    curved = load_shot(shot_path).with_overrides("render", resolution=tuple(resolution))
    rng = np.random.default_rng(3)
    uv = rng.uniform(0.02, 0.98, (3, count, 2))
    radius = rng.uniform(*curved.droplets.radius, (3, count))
    steps = []
    for shot in (curved, plane_like(curved)):
        surface = build_surface(shot.surface, seed=shot.shot.seed).maps()
        wet = np.zeros((64, 64), np.float32)
        frames = [frame_data(shot, surface, place_droplets(shot, uv[i], radius[i]), wet) for i in range(3)]
        steps.append(_scaled_scene(shot, surface, frames, count)[2])
    t_curved, t_plane = _paired(steps, spp, repeats)
    triangles = surface_kind(curved.surface).triangles()
    faces = 0 if triangles is None else len(triangles[3])
    print(
        f"  curved ({curved.shot.name}, {curved.surface.shape}, {faces} triangles) against its unrolled plane, "
        f"{resolution[0]}x{resolution[1]}, {spp} spp, {count} drops: {t_curved:.3f} s/frame, plane {t_plane:.3f} "
        f"s/frame: {t_curved / t_plane:.2f}x (target <= 1.2x)"
    )
    return t_curved, t_plane


STEPS = ("read frame", "update pool", "upload maps", "render", "write")


def _step_seconds(renderer) -> dict[str, float]:
    """The renderer's summed seconds per step so far (ShotRenderer.seconds and its updater's)."""
    return {**renderer.seconds, **renderer.updater.seconds}


def _loops(shot, variant: str, spp: int, frames: int):
    """Seconds per frame of (pipeline, bare mi.render, rebuild every frame), the pool size, the
    memory growth per frame (pipeline, rebuild) and the pipeline's seconds per frame per step."""
    import mitsuba as mi

    from ..render.loop import ShotRenderer, render_shot
    from ..render.scene import load_scene, scene_dict
    from ..sim.stage import ensure_simulation

    with tempfile.TemporaryDirectory() as tmp:
        paths = ShotPaths(Path(tmp))
        ensure_simulation(shot, paths, frames + 1)
        frame_list = list(range(2, frames + 2))
        renderer = ShotRenderer(shot, paths, frame_list, variant)
        it = iter(frame_list * 10)

        def pipeline_batch() -> None:
            # render_shot's own loop (read ahead, update, render, write behind) over the frames.
            render_shot(shot, paths, frame_list, variant, overwrite=True, renderer=renderer)

        def bare_frame() -> None:
            np.array(mi.render(renderer.scene, spp=spp, seed=1))

        def reload_frame() -> None:
            f = next(it)
            scene = load_scene(
                scene_dict(shot, renderer.surface, renderer.frame_data(f), renderer.pool_size)
            )
            np.array(mi.render(scene, spp=spp, seed=f))

        # Interleaved, twice, so drift in the machine's load affects all three alike.
        t_pipe = t_bare = t_reload = 0.0
        grow_pipe = grow_reload = 0.0
        pipeline_batch()  # warm-up (the first batch compiles)
        steps_before = _step_seconds(renderer)
        for _ in range(2):
            before = _rss_mb()
            t_pipe += _timed(pipeline_batch, 1) / frames / 2
            grow_pipe += (_rss_mb() - before) / (2 * frames) / 2
            t_bare += _timed(bare_frame, frames) / 2
            before = _rss_mb()
            t_reload += _timed(reload_frame, frames) / 2
            grow_reload += (_rss_mb() - before) / (frames + 1) / 2
        # The pipeline ran 2 x (warm-up + timed) batches after steps_before: 4 batches of `frames`.
        after = _step_seconds(renderer)
        steps = {k: (after[k] - steps_before[k]) / (4 * frames) for k in STEPS}
        return t_pipe, t_bare, t_reload, renderer.pool_size, grow_pipe, grow_reload, steps


def bench_render(
    shot_path: Path | None = None, resolution=RESOLUTION, frames: int = FRAMES, spp_levels=SPP_LEVELS,
    counts=DROPLET_COUNTS, spp: int = SPP, window=(WINDOW_DROPS, WINDOW_RESOLUTION), passes: dict | None = None,
    curved=(CURVED_DROPS, RESOLUTION),
) -> None:
    from ..render.variants import choose_variant
    from ..testing.checkout import scenes_dir

    shot_path = scenes_dir() / "default.toml" if shot_path is None else shot_path

    if os.environ.get("BENCH_RENDER_PARTS", "all") == "curved":
        bench_curved(count=curved[0], resolution=curved[1], spp=spp)
        return
    variant = choose_variant("auto")
    base_shot = load_shot(shot_path).with_overrides("render", resolution=tuple(resolution))
    print(
        f"bench render: {base_shot.shot.name}, {resolution[0]}x{resolution[1]}, {variant}, "
        f"{frames} frames per loop"
    )
    print(
        "  spp   pipeline  bare render  rebuild/frame   pipeline/bare (target)   rebuild/pipeline (>= 2)"
        "   memory growth MB/frame (pipeline, rebuild)   s/frame per step: " + ", ".join(STEPS)
    )
    for level in spp_levels:
        shot = base_shot.with_overrides("render", spp=level)
        t_pipe, t_bare, t_reload, pool, grow_pipe, grow_reload, steps = _loops(shot, variant, level, frames)
        per_step = ", ".join(f"{steps[k]:.3f}" for k in STEPS)
        print(
            f"  {level:3d}   {t_pipe:7.3f} s  {t_bare:8.3f} s  {t_reload:10.3f} s   "
            f"{t_pipe / t_bare:10.3f} (<= {PIPELINE_TARGET.get(level, '-')})      {t_reload / t_pipe:12.2f}x"
            f"              {grow_pipe:+.1f}, {grow_reload:+.1f}                        {per_step}"
        )
    print(
        f"  (pipeline = read sim frame + update the pool of {pool} drops and the wetness map + render + write EXR;"
        " read frame and write run on the I/O thread beside the render)"
    )
    if os.environ.get("BENCH_RENDER_PARTS", "all") == "overhead":
        return

    from ..sim.surface import build_surface

    surface = build_surface(base_shot.surface, seed=base_shot.shot.seed).maps()
    print(f"  droplet scaling at {spp} spp (update + render per frame), spheres vs one merged mesh:")
    base: dict[str, float] = {}
    for geometry in ("spheres", "mesh"):
        for count in counts:
            per_frame, build = _scaling(base_shot, surface, count, geometry, spp)
            base.setdefault(geometry, per_frame)
            print(
                f"    {geometry:7s} {count:6d} droplets: {per_frame:.3f} s/frame "
                f"({per_frame / base[geometry]:.2f}x of {counts[0]}; scene build {build:.2f} s)"
            )
    print(f"  target: {counts[-1]} droplets no more than 2x the time of {counts[0]}")
    print(f"  the same at constant coverage (radii scaled so all counts cover what {counts[0]} droplets do):")
    for geometry in ("spheres", "mesh"):
        for count in counts[1:]:
            per_frame, _ = _scaling(base_shot, surface, count, geometry, spp, same_cover=True, base_count=counts[0])
            ratio = per_frame / base[geometry]
            print(f"    {geometry:7s} {count:6d} droplets: {per_frame:.3f} s/frame ({ratio:.2f}x of {counts[0]})")
    bench_caps_scaling(shot_path, resolution, counts, spp)
    bench_window(count=window[0], resolution=window[1], spp=spp)
    bench_curved(count=curved[0], resolution=curved[1], spp=spp)
    from .passes import bench_passes

    bench_passes(shot_path, **(passes or {}))


def caps_levers():
    """The caps' tessellation levers measured by `bench_caps_scaling`: (label, tessellation)."""
    from ..render.geometries.caps import CAP_TESSELLATION, CapTessellation

    r, k = CAP_TESSELLATION.rings, CAP_TESSELLATION.segments
    return (
        (f"caps {r}x{k} smooth normals", CapTessellation(r, k, True)),
        (f"caps {r}x{k} flat facets", CapTessellation(r, k, False)),
        (f"caps {2 * r}x{2 * k} flat facets", CapTessellation(2 * r, 2 * k, False)),
        (f"caps {r // 2}x{k // 2} smooth normals", CapTessellation(r // 2, k // 2, True)),
    )


def bench_caps_scaling(
    shot_path: Path | None = None, resolution=RESOLUTION, counts=DROPLET_COUNTS, spp: int = SPP
) -> None:
    """Drop geometries at scale: caps (cap only, closed by its base) against the full low-poly sphere mesh and the
    analytic spheres, per lever: seconds per frame for 10 .. 10000 drops at constant coverage."""
    from ..render.geometries.mesh import MESH_RINGS, MESH_SEGMENTS
    from ..render.variants import choose_variant
    from ..sim.surface import build_surface
    from ..testing.checkout import scenes_dir

    shot_path = scenes_dir() / "default.toml" if shot_path is None else shot_path
    import mitsuba as mi

    mi.set_variant(choose_variant("auto"))
    shot = load_shot(shot_path).with_overrides("render", resolution=tuple(resolution))
    surface = build_surface(shot.surface, seed=shot.shot.seed).maps()
    print(f"  caps at {spp} spp, {resolution[0]}x{resolution[1]}, constant coverage (update + render per frame):")
    # The shipped choice first: tessellation from the drops' size on screen (scene_cap_tessellation).
    levers = [("caps by size on screen (auto)", "caps", None, -1)]
    levers += [(label, "caps", tess, tess.triangles) for label, tess in caps_levers()]
    levers.append((f"full sphere mesh {MESH_RINGS}x{MESH_SEGMENTS} flat", "mesh", None, 2 * MESH_RINGS * MESH_SEGMENTS))
    levers.append(("analytic spheres", "spheres", None, 0))
    for label, geometry, tess, tris in levers:
        figures = []
        for count in counts:
            if geometry == "spheres" and count > 1000:
                continue  # thousands of sphere shapes: minutes per frame here, not a contender
            cover = count != counts[0]
            per_frame, _ = _scaling(
                shot, surface, count, geometry, spp, same_cover=cover, tess=tess, base_count=counts[0]
            )
            figures.append((count, per_frame))
        base = figures[0][1]
        cells = ", ".join(f"{c}: {t:.3f} s ({t / base:.2f}x)" for c, t in figures)
        per_drop = "  var" if tris < 0 else f"{tris:5d}"
        print(f"    {label:30s} {per_drop} tri/drop  {cells}")
    print(f"  target: {counts[-1]} drops within 2x the frame time of {counts[0]} at constant coverage")


# `droplets bench render --quick`: every part at a toy size (it runs; its figures mean nothing).
QUICK = {
    "resolution": (32, 18), "frames": 1, "spp_levels": (1,), "counts": (2, 4), "spp": 1, "window": (4, (32, 18)),
    "curved": (4, (32, 18)),
    "passes": {"resolution": (32, 18), "frames": 1, "spp": 1},
}
