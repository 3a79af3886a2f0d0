"""The render loop: a simulation folder -> path-traced EXR frames (model.md sections 5, 6, 7).

Everything comes from the simulation output (`io.simframes`): surface maps, droplet tables and
wetness maps, so a simulation folder alone is enough to render. One Mitsuba scene per process,
built from the first frame to render and then updated in place frame by frame
(`update.FrameUpdater`), so after frame 1 nothing is compiled again. Each frame is
written atomically as `frames/<shot>.FFFF.exr`: half RGBA in linear Rec.709, optional AOVs
(Z, N, albedo, droplet mask) and header attributes that say how it was made. Frames already on
disk are skipped unless `overwrite`, so an interrupted batch resumes where it stopped.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import colour
import numpy as np

from .. import __version__
from ..config import Shot
from ..io.images import read_exr, read_exr_header, to_srgb8, write_exr, write_png
from ..io.simframes import ShotPaths, SurfaceMaps, read_droplets, read_manifest, read_surface_maps, read_trail
from .samplers import pass_count, rendered_spp, sampler_passes

REC709 = colour.RGB_COLOURSPACES["ITU-R BT.709"]
# Coverage samples per pixel side for the droplet mask (n x n primary rays per pixel).
MASK_SUBSAMPLES = 2


def chromaticities() -> tuple[float, ...]:
    """Rec.709 primaries and D65 white point (rx, ry, gx, gy, bx, by, wx, wy), from colour-science."""
    return tuple(float(x) for x in np.concatenate([REC709.primaries.ravel(), REC709.whitepoint]))


# --- EXR frames ----------------------------------------------------------------------------


@dataclass(frozen=True)
class FrameKeys:
    """What made a frame, stored in its header: a rerun renders again frames whose keys differ."""

    simulation: str
    """The simulation's settings hash (sim/manifest.json)."""
    render: str
    """Hash of the simulation key and every render, camera and light setting."""


def frame_keys(shot: Shot, sim: ShotPaths) -> FrameKeys:
    manifest = read_manifest(sim) or {}
    simulation = str(manifest.get("simulation_key", ""))
    return FrameKeys(simulation=simulation, render=shot.render_key(simulation))


def frame_is_current(path: Path, keys: FrameKeys) -> bool:
    """The frame exists, its header opens and says it was made from these keys."""
    try:
        header = read_exr_header(path)
    except Exception:  # missing, truncated or foreign: render it again
        return False
    return header.get("renderKey") == keys.render and header.get("simulationKey") == keys.simulation


def frame_attributes(
    shot: Shot, frame: int, spp: int, seed: int, variant: str, keys: FrameKeys | None = None,
    denoised: str | None = None,
) -> dict[str, Any]:
    """The header of a frame; `denoised`: what denoised it (e.g. 'oidn 2.5.1'), None if nothing did."""
    import mitsuba as mi

    made_from = {} if keys is None else {"simulationKey": keys.simulation, "renderKey": keys.render}
    return {
        **made_from,
        **({} if denoised is None else {"denoised": denoised}),
        "chromaticities": chromaticities(),
        "shot": shot.shot.name,
        "frame": int(frame),
        "spp": rendered_spp(shot.render.sampler, int(spp)),
        **({} if rendered_spp(shot.render.sampler, int(spp)) == spp else {"sppRequested": int(spp)}),
        "sampler": shot.render.sampler,
        # The clamp lives in droplet_path; the scalar variant renders with Mitsuba's `path`.
        **({} if shot.render.clamp is None or variant.startswith("scalar") else {"clamp": float(shot.render.clamp)}),
        "seed": int(seed),
        "variant": variant,
        "pipelineVersion": f"droplets {__version__}",
        "mitsubaVersion": mi.__version__,
    }


def exr_channels(
    image: np.ndarray, mask: np.ndarray | None, denoised: np.ndarray | None = None, aovs: bool | None = None
) -> dict[str, np.ndarray]:
    """Name the rendered tensor's channels as compositing tools expect.

    image: (H, W, 4) RGBA, or (H, W, 11) RGBA + depth, sh_normal xyz, albedo rgb (the `aov`
    integrator's order). mask: (H, W) droplet coverage or None. denoised: (H, W, 3) RGB or None;
    given, it is the main RGB (alpha stays the render's) and the noisy beauty becomes the layer
    `noisy.R/G/B`. aovs: write the AOVs (default: when the image has them).
    """
    aovs = image.shape[-1] > 4 if aovs is None else aovs and image.shape[-1] > 4
    if denoised is None:
        channels = {"RGBA": image[..., :4].astype(np.float16)}
    else:
        channels = {"RGBA": np.concatenate([denoised[..., :3], image[..., 3:4]], axis=-1).astype(np.float16)}
        for i, c in enumerate("RGB"):
            channels[f"noisy.{c}"] = image[..., i].astype(np.float16)
    if aovs:
        alpha = image[..., 3]
        depth = image[..., 4].astype(np.float32)
        # The film averages depth over all of a pixel's samples, misses counting 0: dividing by
        # the coverage (alpha) gives the mean depth of the hits. No hit: far away, as compositors
        # read Z.
        with np.errstate(divide="ignore", invalid="ignore"):
            channels["Z"] = np.where(alpha > 1e-4, depth / alpha, np.inf).astype(np.float32)
        for i, axis in enumerate("XYZ"):
            channels[f"N.{axis}"] = image[..., 5 + i].astype(np.float16)
        for i, c in enumerate("RGB"):
            channels[f"albedo.{c}"] = image[..., 8 + i].astype(np.float16)
    if mask is not None:
        channels["droplet.Y"] = mask.astype(np.float16)
    return channels


# --- previews ------------------------------------------------------------------------------


def contact_sheet(pngs: Sequence[Path], path: Path, columns: int = 6, thumb_width: int = 240) -> Path | None:
    """Tile frame previews into one PNG (thumbnails, in frame order)."""
    import imageio.v3 as iio
    from PIL import Image

    if not pngs:
        return None
    thumbs = []
    for p in pngs:
        img = Image.fromarray(iio.imread(p)[..., :3])
        h = max(1, round(img.height * thumb_width / img.width))
        thumbs.append(np.asarray(img.resize((thumb_width, h), Image.Resampling.LANCZOS)))
    h, w = thumbs[0].shape[:2]
    cols = min(columns, len(thumbs))
    rows = -(-len(thumbs) // cols)
    gap = 4
    sheet = np.full((rows * (h + gap) + gap, cols * (w + gap) + gap, 3), 24, dtype=np.uint8)
    for i, t in enumerate(thumbs):
        r, c = divmod(i, cols)
        sheet[
            gap + r * (h + gap) : gap + r * (h + gap) + h, gap + c * (w + gap) : gap + c * (w + gap) + w
        ] = t[:h, :w]
    write_png(path, sheet)
    return path


# --- sample passes -------------------------------------------------------------------------

# Samples (pixels x spp) one `mi.render` call may take. Mitsuba's JIT variants index a render's
# wavefront with 32-bit integers and crash (SIGSEGV) above 2^32 samples; 2^30 keeps a margin
# and still renders a 4K frame in passes of 128 spp (8 passes for 1024 spp).
MAX_PASS_SAMPLES = 2**30
# The film sums a pixel's samples with atomic adds, so the sum is the same in every run only if
# no two drjit threads add into one pixel. With a box filter a pixel receives only its own
# samples, which Mitsuba lays out as spp consecutive lanes (lane i -> pixel i // spp). drjit's
# LLVM backend hands out work in blocks of LLVM_BLOCK_LANES lanes (drjit-core llvm_ts.cpp,
# `jitc_llvm_block_size`), so a pass whose spp is a power of two up to that size never splits a
# pixel between two blocks. Small wavefronts (up to 2 x LLVM_BLOCK_LANES x threads lanes) are cut
# into 2 x threads blocks of any multiple of the SIMD width instead: safe only while a pixel's
# samples fill at most two SIMD packets (two adds commute), i.e. spp <= SMALL_PASS_SPP for any
# width >= 4; bigger passes of such a small wavefront render on one drjit thread.
LLVM_BLOCK_LANES = 16384
SMALL_PASS_SPP = 8
# CUDA: one warp (32 lanes) pre-sums its samples of a pixel into one atomic add, so up to two
# warps per pixel (two adds commute) keep the sum exact. (Not verified on a GPU here.)
CUDA_PASS_SPP = 64
# Pass k > 0 of a frame rendered with seed s uses seed s + k * PASS_SEED_STRIDE: above the largest
# frame number a shot may have (config: frames <= 100 000), so no two (frame, pass) pairs share
# a seed (Mitsuba combines the seed with each lane's index into that lane's random stream).
PASS_SEED_STRIDE = 2**17
# Samples per pixel of the denoiser's albedo and normal guides when render.aovs is off (at most
# the frame's spp): they vary only across edges, so a few samples antialias them.
GUIDE_SPP = 8


def sample_passes(
    pixels: int, spp: int, limit: int = MAX_PASS_SAMPLES, max_pass_spp: int = LLVM_BLOCK_LANES
) -> list[int]:
    """Split `spp` samples per pixel into passes, largest first: each a power of two, at most
    `max_pass_spp`, with pixels x pass <= `limit`; they add up to `spp` exactly. The same
    (pixels, spp, limit) always gives the same passes (so the same seeds and the same image).
    The `independent` sampler's rule; `samplers.sampler_passes` has every sampler's."""
    return sampler_passes("independent", pixels, spp, limit, max_pass_spp)


def pass_seed(seed: int, index: int) -> int:
    """The seed of pass `index` of a frame rendered with `seed` (pass 0: the seed itself)."""
    return seed + index * PASS_SEED_STRIDE


# --- the renderer --------------------------------------------------------------------------


@dataclass
class RenderResult:
    rendered: list[int] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    stale: list[int] = field(default_factory=list)
    """Frames that were there but made from another simulation or other settings: rendered again."""
    seconds: list[float] = field(default_factory=list)
    """Per rendered frame: render (and denoise) time, without the write that overlaps the next frame."""
    denoise_seconds: list[float] = field(default_factory=list)
    """Per rendered frame, with render.denoise: the part of `seconds` spent denoising (guides + OIDN)."""
    variant: str = ""
    previews: list[Path] = field(default_factory=list)
    contact_sheet: Path | None = None


class ShotRenderer:
    """One loaded scene for a shot; `render_frame(f)` updates it to frame f and renders."""

    def __init__(
        self, shot: Shot, sim: ShotPaths, frames: Sequence[int], variant: str, surface: SurfaceMaps | None = None
    ):
        import mitsuba as mi

        from .frame import frame_data
        from .scene import scene_dict
        from .update import FrameUpdater

        mi.set_variant(variant)
        self.mi = mi
        self.shot = shot
        self.sim = sim
        self.variant = variant
        self.surface = surface if surface is not None else read_surface_maps(sim)
        self._frame_data = frame_data
        # The pool holds the most droplets any frame of this batch shows, so the scene's shape
        # (and with it the compiled kernels) stays the same for the whole batch.
        self.pool_size = max((int(read_droplets(sim.droplets(f))["alive"].sum()) for f in frames), default=0)
        first = self.frame_data(frames[0])
        self.scene = mi.load_dict(scene_dict(shot, self.surface, first, self.pool_size))
        # Denoising needs albedo and normal guides. Without render.aovs they come from a pass of
        # their own (`denoise_guides`): wrapping the beauty's integrator in `aov` measured 4x slower
        # (640x360, 32 spp: 8.9 s against 2.1 s plain + 1.0 s for an aov-only pass at 32 spp).
        self._guide_integrator = None
        if shot.render.denoise and not shot.render.aovs:
            self._guide_integrator = mi.load_dict({"type": "aov", "aovs": "n:sh_normal,alb:albedo"})
        self.updater = FrameUpdater(shot, self.scene, self.pool_size)
        self._pending: tuple[int, Future] | None = None
        # Samples per `mi.render` pass (MAX_PASS_SAMPLES; tests lower it to see frames split).
        self.pass_limit = MAX_PASS_SAMPLES

    def prefetch(self, frame: int, executor: Executor) -> None:
        """Start reading `frame`'s simulation output on `executor`; `update(frame)` will use it."""
        self._pending = (frame, executor.submit(self.frame_data, frame))

    def frame_data(self, frame: int):
        return self._frame_data(
            self.shot,
            self.surface,
            read_droplets(self.sim.droplets(frame)),
            read_trail(self.sim.trail(frame)),
        )

    def update(self, frame: int) -> None:
        pending, self._pending = self._pending, None
        data = pending[1].result() if pending is not None and pending[0] == frame else self.frame_data(frame)
        self.updater.update(data)

    def render_frame(self, frame: int, spp: int | None = None, seed: int | None = None) -> np.ndarray:
        """Update the scene to `frame` and render it: (H, W, C) float32 (RGBA [+ AOVs]).

        JIT variants render in passes (`sample_passes`, seeds `pass_seed`), summed in float64 in
        pass order and weighted by each pass's spp, so a frame takes any spp and comes out
        byte-identical on every run and drjit thread count (see LLVM_BLOCK_LANES)."""
        import drjit as dr

        self.update(frame)
        spp = self.shot.render.spp if spp is None else spp
        seed = frame if seed is None else seed
        film = self.scene.sensors()[0].film()
        pixels = int(np.prod(film.crop_size()))
        sampler = self.shot.render.sampler
        if not dr.is_jit_v(self.mi.Float) and sampler == "independent":  # scalar: no wavefront limit
            passes = [spp]
        else:  # each pass a power of two the sampler takes as it is (render/samplers.py)
            top = CUDA_PASS_SPP if self.variant.startswith("cuda") else LLVM_BLOCK_LANES
            passes = sampler_passes(sampler, pixels, spp, self.pass_limit, top)
        if len(passes) > 1 and not (0 <= seed < PASS_SEED_STRIDE and len(passes) <= 2**32 // PASS_SEED_STRIDE):
            raise ValueError(f"seed {seed} with {len(passes)} passes: pass seeds would overlap another frame's")
        if len(passes) == 1:  # one pass: the film's own average, bit for bit
            return self._render_pass(pixels, passes[0], seed)
        total = None
        for index, n in enumerate(passes):
            image = self._render_pass(pixels, n, pass_seed(seed, index)).astype(np.float64) * n
            total = image if total is None else total + image
        return (total / sum(passes)).astype(np.float32)

    def _render_pass(self, pixels: int, spp: int, seed: int) -> np.ndarray:
        import drjit as dr

        threads = dr.thread_count()
        small = pixels * spp <= 2 * LLVM_BLOCK_LANES * threads
        if not (self.variant.startswith("llvm") and threads > 1 and small and spp > SMALL_PASS_SPP):
            return np.array(self.mi.render(self.scene, spp=spp, seed=seed), dtype=np.float32)
        # A small wavefront that drjit would cut into blocks splitting pixels (LLVM_BLOCK_LANES).
        dr.set_thread_count(1)
        try:
            return np.array(self.mi.render(self.scene, spp=spp, seed=seed), dtype=np.float32)
        finally:
            dr.set_thread_count(threads)

    def denoise_guides(self, image: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """(albedo, normal), each (H, W, 3) float32, of the frame the scene is at: the AOVs of
        `image` when it has them, else a pass of the `aov` integrator alone at the largest count up
        to GUIDE_SPP the shot's sampler takes as it is (a power of two up to SMALL_PASS_SPP, so
        byte-identical on every run and thread count)."""
        if image.shape[-1] >= 11:
            return image[..., 8:11], image[..., 5:8]
        if self._guide_integrator is None:
            raise ValueError("denoise_guides: the renderer was built without render.denoise")
        spp = pass_count(self.shot.render.sampler, min(GUIDE_SPP, self.shot.render.spp))
        guides = np.array(self.mi.render(self.scene, integrator=self._guide_integrator, spp=spp, seed=seed))
        return guides[..., 3:6].astype(np.float32), guides[..., 0:3].astype(np.float32)

    def droplet_mask(self) -> np.ndarray:
        """Fraction of each pixel's primary rays (n x n stratified) that hit a droplet first."""
        from .integrators import droplet_coverage

        return droplet_coverage(self.scene, MASK_SUBSAMPLES)


def render_shot(
    shot: Shot,
    paths: ShotPaths,
    frames: Sequence[int],
    variant: str,
    overwrite: bool = False,
    preview: bool = False,
    progress: Callable[[int, int], None] | None = None,
    sim: ShotPaths | None = None,
    renderer: ShotRenderer | None = None,
) -> RenderResult:
    """Render `frames` of a simulated shot (simulation in `sim`, default `paths`) into
    paths.frames; returns what was done. `renderer`: an already built scene to reuse (bench)."""
    result = RenderResult(variant=variant)
    sim = sim if sim is not None else paths
    keys = frame_keys(shot, sim)
    todo = [f for f in frames if overwrite or not frame_is_current(paths.frame(shot.shot.name, f), keys)]
    result.skipped = [f for f in frames if f not in todo]
    result.stale = [f for f in todo if not overwrite and paths.frame(shot.shot.name, f).exists()]
    _remove_stale_partials(paths)
    denoiser = None
    if shot.render.denoise and todo:  # pyoidn missing: one line before any bar or frame
        from .denoise import denoise, oidn_version

        denoiser = f"oidn {oidn_version()}"
    if progress is not None:
        progress(0, len(todo))
    if todo:
        if renderer is None:
            renderer = ShotRenderer(shot, sim, todo, variant)
        spp = shot.render.spp
        # Reading frame f + 1 and writing frame f - 1 run on a worker thread while frame f
        # renders (drjit releases the GIL while its kernels run), hiding the file I/O.
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="frame-io") as io:
            writing: Future | None = None
            for done, frame in enumerate(todo, start=1):
                start = time.perf_counter()
                image = renderer.render_frame(frame, spp=spp, seed=frame)
                denoised = None
                if denoiser is not None:
                    started = time.perf_counter()
                    albedo, normal = renderer.denoise_guides(image, frame)
                    denoised = denoise(image[..., :3], albedo, normal)
                    result.denoise_seconds.append(time.perf_counter() - started)
                mask = renderer.droplet_mask() if shot.render.aovs else None
                if done < len(todo):
                    renderer.prefetch(todo[done], io)
                if writing is not None:
                    writing.result()  # one frame in flight at most; raises what the write raised
                writing = io.submit(
                    _write_frame, shot, paths, frame, image, mask, spp, variant, preview, keys, denoised, denoiser
                )
                result.rendered.append(frame)
                result.seconds.append(time.perf_counter() - start)
                if progress is not None and done < len(todo):
                    progress(done, len(todo))
            if writing is not None:
                writing.result()
            if progress is not None:
                progress(len(todo), len(todo))
    if preview:
        result.previews = _previews_for(shot, paths, frames)
        result.contact_sheet = contact_sheet(result.previews, paths.frames / f"{shot.shot.name}.contact.png")
    return result


def _write_frame(
    shot: Shot, paths: ShotPaths, frame: int, image: np.ndarray, mask, spp: int, variant: str, preview: bool,
    keys: FrameKeys, denoised: np.ndarray | None = None, denoiser: str | None = None,
) -> None:
    out = paths.frame(shot.shot.name, frame)
    channels = exr_channels(image, mask, denoised, aovs=shot.render.aovs)
    write_exr(out, channels, frame_attributes(shot, frame, spp, frame, variant, keys, denoiser))
    if preview:
        rgb = image[..., :3] if denoised is None else denoised
        write_png(paths.frame(shot.shot.name, frame, "png"), to_srgb8(rgb))


def _previews_for(shot: Shot, paths: ShotPaths, frames: Sequence[int]) -> list[Path]:
    """PNG previews of `frames`, made from the EXRs on disk for frames rendered earlier."""
    pngs = []
    for f in frames:
        png = paths.frame(shot.shot.name, f, "png")
        exr = paths.frame(shot.shot.name, f)
        if not png.exists() and exr.exists():
            channels, _ = read_exr(exr)
            write_png(png, to_srgb8(channels["RGBA"][..., :3]))
        if png.exists():
            pngs.append(png)
    return pngs


def _remove_stale_partials(paths: ShotPaths) -> None:
    """A killed render leaves its temporary `.NAME.partial` behind: never a frame, safe to drop."""
    if paths.frames.is_dir():
        for tmp in paths.frames.glob(".*.partial"):
            tmp.unlink(missing_ok=True)
