"""Reading and writing what passes between the stages: simulation frames and EXR images.

The layout of a shot's output folder (model.md section 7) is the contract between the
simulation and the render stage; every write goes to a temporary name and is renamed, so a
killed run never leaves a half-written file behind.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import OpenEXR

FRAME_DIGITS = 4
DROPLET_FIELDS = ("id", "uv", "position", "velocity", "radius", "mass", "alive")


@dataclass(frozen=True)
class ShotPaths:
    """Where a shot's files live below its output folder."""

    root: Path

    @property
    def shot_file(self) -> Path:
        return self.root / "shot.toml"

    @property
    def sim(self) -> Path:
        return self.root / "sim"

    @property
    def normals(self) -> Path:
        return self.sim / "normals.exr"

    @property
    def manifest(self) -> Path:
        return self.sim / "manifest.json"

    def droplets(self, frame: int) -> Path:
        return self.sim / f"droplets.{frame:0{FRAME_DIGITS}d}.npz"

    def trail(self, frame: int) -> Path:
        return self.sim / f"trail.{frame:0{FRAME_DIGITS}d}.exr"

    @property
    def frames(self) -> Path:
        return self.root / "frames"

    def frame(self, name: str, frame: int, suffix: str = "exr") -> Path:
        return self.frames / f"{name}.{frame:0{FRAME_DIGITS}d}.{suffix}"


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it over `path` only if the block succeeds."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json(path: Path, data: Any) -> None:
    write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


# --- EXR ---------------------------------------------------------------------------------------


def write_exr(
    path: Path,
    channels: dict[str, np.ndarray],
    attributes: dict[str, Any] | None = None,
    compression: Any = OpenEXR.ZIP_COMPRESSION,
) -> None:
    """Write a scanline EXR atomically. `channels` maps names ('Y', 'RGB', 'RGBA', 'Z', 'N.X' ...)
    to float16/float32 arrays (H, W) or (H, W, C); extra header `attributes` are stored as given."""
    header: dict[str, Any] = {"compression": compression, "type": OpenEXR.scanlineimage}
    header.update(attributes or {})
    data = {name: np.ascontiguousarray(arr) for name, arr in channels.items()}
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, data) as exr:
            exr.write(str(tmp))


def read_exr(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """All channels (as the file groups them, e.g. 'RGB' or 'Y') and the header of an EXR."""
    with OpenEXR.File(str(path), separate_channels=False) as exr:
        channels = {name: np.array(ch.pixels) for name, ch in exr.channels().items()}
        return channels, dict(exr.header())


def read_exr_rgb(path: Path) -> np.ndarray:
    """The RGB channels of an EXR as float32 (H, W, 3); a single-channel image is repeated."""
    channels, _ = read_exr(Path(path))
    for name in ("RGB", "RGBA"):
        if name in channels:
            return np.ascontiguousarray(channels[name][..., :3], dtype=np.float32)
    if len(channels) == 1:
        only = next(iter(channels.values()))
        if only.ndim == 2:
            return np.repeat(only[..., None], 3, axis=2).astype(np.float32)
    raise ValueError(f"no RGB channels in {path} (found {sorted(channels)})")


def write_trail(path: Path, wetness: np.ndarray) -> None:
    """The wetness map (H, W) in [0, 1] as one float channel 'Y'."""
    write_exr(path, {"Y": wetness.astype(np.float32)})


def read_trail(path: Path) -> np.ndarray:
    channels, _ = read_exr(path)
    return channels["Y"]


def write_normals(path: Path, encoded: np.ndarray) -> None:
    """The encoded tangent-space normal map (n + 1) / 2, float32 RGB, as the render reads it."""
    write_exr(path, {"RGB": encoded.astype(np.float32)}, {"encoding": "(n_ts + 1) / 2, +x = +u, +y = +v"})


def read_normals(path: Path) -> np.ndarray:
    return read_exr_rgb(path)


# --- 8-bit previews ------------------------------------------------------------------------


def to_srgb8(rgb: np.ndarray) -> np.ndarray:
    """Linear Rec.709 -> 8-bit sRGB through colour-science's encoding (clipped, no tone curve)."""
    import colour

    encoded = colour.cctf_encoding(np.clip(rgb.astype(np.float64), 0.0, 1.0), function="sRGB")
    return np.round(np.clip(encoded, 0, 1) * 255).astype(np.uint8)


def write_png(path: Path, rgb8: np.ndarray) -> None:
    import imageio.v3 as iio

    with atomic_path(path) as tmp:
        iio.imwrite(tmp, rgb8, extension=".png")


# --- droplet states --------------------------------------------------------------------------


def write_droplets(path: Path, **arrays: np.ndarray) -> None:
    """One frame of droplet states (model.md section 7): id, uv, position, velocity, radius, mass, alive."""
    missing = set(DROPLET_FIELDS) - arrays.keys()
    if missing:
        raise ValueError(f"droplet frame lacks {sorted(missing)}")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            # np.savez stores fixed zip timestamps, so the same arrays give the same bytes.
            np.savez(fh, **{k: arrays[k] for k in DROPLET_FIELDS})


def read_droplets(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {k: data[k] for k in DROPLET_FIELDS}
