"""Up-front estimates of what a job needs (memory, disk), so a job this machine cannot hold is
refused before anything is allocated or written, with the reason and what to lower.

The per-item figures are deliberately generous upper bounds measured on the shipped code paths
(simulation arrays and segment buffers, the droplet pool's mesh and BVH, film and image copies).
"""

from __future__ import annotations

import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from .config import Shot
from .errors import InputError
from .texels import longer_side_shape

GIB = 2**30
# Simulation: state (11 float64), segment buffer (up to substeps + 2 capsules of 5 float64),
# the frame table and its npz copy.
SIM_BYTES_PER_DROPLET = 1024
# Surface maps: texture, height, float64 normals, encoded normals and gradient temporaries.
SIM_BYTES_PER_TEXEL = 128
TRAIL_BYTES_PER_TEXEL = 16
# One droplet frame on disk (npz, uncompressed): id, uv, position, velocity, radius, mass, alive.
DISK_BYTES_PER_DROPLET = 8 * (1 + 2 + 3 + 3 + 1 + 1 + 1 + 3 + 1) + 1  # with elongation, heading, parent
# Render: the merged droplet mesh (84 vertices, 144 triangles) with its BVH, per pool droplet.
RENDER_BYTES_PER_DROPLET = 16 * 1024
# Film (accumulation and developed copies), float32 and float64 numpy copies, half output.
RENDER_BYTES_PER_PIXEL_CHANNEL = 4 * 2 + 4 + 8 + 2
# Samples cost no memory of their own: a pass is one kernel (symbolic loops) that writes only
# into the film. Measured here: peak memory 138 MB at 16 spp, 117 MB at 4096 spp (236 M samples).
# The share of the available memory a job may plan to use.
MEMORY_SHARE = 0.8


@dataclass(frozen=True)
class Estimate:
    memory: int
    """Bytes of memory the job holds at its peak."""
    what: str
    """What dominates, in words, and the keys to lower."""


def available_memory() -> int:
    """Bytes this process can still allocate (Linux MemAvailable; the physical total elsewhere)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def _texels(shot: Shot) -> int:
    rows, cols = longer_side_shape(shot.surface.size, shot.trail.resolution)
    return rows * cols


def drop_count(shot: Shot) -> int:
    """The most drops a shot can hold: those at the start, the beads and all the rain."""
    width, height = shot.surface.size
    rain = shot.rain.rate * width * height * shot.shot.frames / shot.shot.fps
    return shot.droplets.count + shot.rain.beads + math.ceil(rain)


def simulation_estimate(shot: Shot) -> Estimate:
    n = drop_count(shot)
    texels = shot.surface.resolution**2
    memory = n * SIM_BYTES_PER_DROPLET + texels * SIM_BYTES_PER_TEXEL + _texels(shot) * TRAIL_BYTES_PER_TEXEL
    return Estimate(
        memory,
        f"{n} drops (droplets.count, rain.beads, rain.rate), a {shot.trail.resolution}-texel trail (trail.resolution)",
    )


def render_estimate(shot: Shot) -> Estimate:
    width, height = shot.render.resolution
    channels = 12 + 1 if shot.render.aovs else 4
    pixels = width * height
    memory = (
        pixels * channels * RENDER_BYTES_PER_PIXEL_CHANNEL
        + drop_count(shot) * RENDER_BYTES_PER_DROPLET
        + _texels(shot) * TRAIL_BYTES_PER_TEXEL
    )
    what = (
        f"{width}x{height} frames with {channels} channels (render.resolution, render.aovs), "
        f"{drop_count(shot)} drops (droplets.count, rain.beads, rain.rate)"
    )
    return Estimate(memory, what)


def check_memory(estimate: Estimate, stage: str, available: int | None = None) -> None:
    available = available_memory() if available is None else available
    if estimate.memory > MEMORY_SHARE * available:
        raise InputError(
            f"{stage}: needs about {estimate.memory / GIB:.1f} GiB of memory for {estimate.what}; "
            f"this machine has {available / GIB:.1f} GiB available: lower those keys"
        )


def check_disk(shot: Shot, out: Path, frames: int | None = None) -> None:
    """The simulation output must fit on the disk that holds `out`."""
    frames = shot.shot.frames if frames is None else frames
    need = frames * (drop_count(shot) * DISK_BYTES_PER_DROPLET + _texels(shot) * 4)
    folder = next((p for p in (out, *out.parents) if p.exists()), Path("."))
    free = shutil.disk_usage(folder).free
    if need > free:
        raise InputError(
            f"simulate: {frames} frames of {drop_count(shot)} drops take about {need / GIB:.1f} GiB on disk, "
            f"{folder} has {free / GIB:.1f} GiB free: lower shot.frames or droplets.count"
        )
