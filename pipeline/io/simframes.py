"""The simulation output on disk (model.md section 7): the only contract between the stages.

A shot's output folder holds `shot.toml` (the resolved shot), `sim/` (per-frame droplet tables
and wetness maps, plus the surface maps the render shades with, written once) and `frames/`.
The simulation writes it through this module and the render reads it through this module;
neither stage imports the other. `sim/manifest.json` is written last: without it a `sim/`
folder is incomplete.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from .images import atomic_path, read_exr, read_exr_header, read_exr_rgb, write_exr, write_json

FRAME_DIGITS = 4
DROPLET_FIELDS = ("id", "uv", "position", "velocity", "radius", "mass", "alive")
DEFAULT_OUTPUT_ROOT = Path("outputs")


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
    def albedo(self) -> Path:
        return self.sim / "albedo.exr"

    @property
    def roughness(self) -> Path:
        return self.sim / "roughness.exr"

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


class SimulationFileError(InputError):
    """A file of a simulation folder is missing or damaged (a killed copy, a full disk)."""


def _damaged(path: Path, exc: BaseException) -> SimulationFileError:
    reason = (str(exc).splitlines() or [type(exc).__name__])[0]
    return SimulationFileError(
        f"{path}: cannot read this simulation file ({reason}); simulate the shot again "
        f"(`droplets simulate SHOT`, or delete {path.parent} and render)"
    )


def shot_paths(name: str, out: str | Path | None = None) -> ShotPaths:
    """`--out DIR` when given, else outputs/<shot name>/."""
    return ShotPaths(Path(out) if out is not None else DEFAULT_OUTPUT_ROOT / name)


# --- the surface, written once per shot ------------------------------------------------------


@dataclass(frozen=True)
class SurfaceMaps:
    """What the render needs about the surface, in the maps' row convention (row 0 = v = 1)."""

    albedo: np.ndarray
    """Linear RGB base colour, float32 (H, W, 3)."""
    normal_map: np.ndarray
    """Encoded tangent-space normal map (n_ts + 1) / 2, float32 (H, W, 3), +x = +u, +y = +v."""
    roughness: np.ndarray | None = None
    """Dry roughness (alpha) map, float32 (H, W), from surface.roughness_map; None: trail.dry_roughness."""


def write_surface_maps(paths: ShotPaths, maps: SurfaceMaps) -> None:
    # float32 EXR with lossless ZIP: the render reads back exactly the arrays the simulation used.
    write_exr(paths.normals, {"RGB": maps.normal_map.astype(np.float32)},
              {"encoding": "(n_ts + 1) / 2, +x = +u, +y = +v"})
    write_exr(paths.albedo, {"RGB": maps.albedo.astype(np.float32)}, {"encoding": "linear Rec.709"})
    if maps.roughness is not None:
        write_exr(paths.roughness, {"Y": maps.roughness.astype(np.float32)}, {"encoding": "roughness alpha"})
    else:
        paths.roughness.unlink(missing_ok=True)  # a stale map of an earlier simulation must not be read


def read_surface_maps(paths: ShotPaths) -> SurfaceMaps:
    maps = {}
    for name, path in (("albedo", paths.albedo), ("normal_map", paths.normals)):
        try:
            maps[name] = read_exr_rgb(path)
        except Exception as exc:
            raise _damaged(path, exc) from None
    if paths.roughness.exists():
        try:
            maps["roughness"] = read_exr(paths.roughness)[0]["Y"]
        except Exception as exc:
            raise _damaged(paths.roughness, exc) from None
    return SurfaceMaps(**maps)


# --- per-frame droplet tables and wetness maps -------------------------------------------------


def write_trail(path: Path, wetness: np.ndarray) -> None:
    """The wetness map (H, W) in [0, 1] as one float channel 'Y'."""
    write_exr(path, {"Y": wetness.astype(np.float32)})


def read_trail(path: Path) -> np.ndarray:
    try:
        channels, _ = read_exr(path)
        return channels["Y"]
    except Exception as exc:
        raise _damaged(path, exc) from None


def write_droplets(path: Path, **arrays: np.ndarray) -> None:
    """One frame of droplet states (model.md section 7): id, uv, position, velocity, radius, mass,
    alive, and any further per-droplet fields a model adds."""
    missing = set(DROPLET_FIELDS) - arrays.keys()
    if missing:
        raise ValueError(f"droplet frame lacks {sorted(missing)}")
    ordered = {k: arrays[k] for k in DROPLET_FIELDS} | {k: v for k, v in arrays.items() if k not in DROPLET_FIELDS}
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            # np.savez stores fixed zip timestamps, so the same arrays give the same bytes.
            np.savez(fh, **ordered)


def read_droplets(path: Path) -> dict[str, np.ndarray]:
    """Every field of a droplet frame; a reader uses the fields it knows and ignores the rest."""
    try:
        with np.load(path) as data:
            table = {k: data[k] for k in data.files}
    except Exception as exc:
        raise _damaged(path, exc) from None
    missing = [k for k in DROPLET_FIELDS if k not in table]
    if missing:
        raise _damaged(path, KeyError(f"no field {missing[0]!r}"))
    return table


def check_simulation_files(paths: ShotPaths, frames: int) -> None:
    """Every file of `frames` frames is there and opens (npz directory, EXR header), else
    SimulationFileError naming the first that does not: a cheap test for a folder damaged after
    its manifest was written. Deeper damage shows, named the same way, when it is read."""
    import zipfile

    for f in range(1, frames + 1):
        try:
            with zipfile.ZipFile(paths.droplets(f)):  # a truncated zip has no central directory
                pass
        except Exception as exc:
            raise _damaged(paths.droplets(f), exc) from None
    for exr in (paths.normals, paths.albedo, *(paths.trail(f) for f in range(1, frames + 1))):
        try:
            read_exr_header(exr)
        except Exception as exc:
            raise _damaged(exr, exc) from None


def simulation_files_look_whole(paths: ShotPaths, frames: int) -> bool:
    try:
        check_simulation_files(paths, frames)
    except SimulationFileError:
        return False
    return True


# --- the manifest, written last -----------------------------------------------------------------


def write_manifest(paths: ShotPaths, manifest: dict) -> None:
    write_json(paths.manifest, manifest)


def read_manifest(paths: ShotPaths) -> dict | None:
    try:
        return json.loads(paths.manifest.read_text())
    except (OSError, ValueError):
        return None
