"""Compositing passes (render/outputs/motion.py, cryptomatte.py, aovs.py): motion vectors checked
against the drops' positions projected by a pinhole written here, Cryptomatte decoded by the
specification's procedure written here and by the `cryptomatte-api` package, planar depth. Each
check is shown to reject a mutation. Tiny renders (160x90, 2 spp) from hand-written simulations.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from pathlib import Path

import mmh3
import numpy as np
import OpenEXR
import pytest

from pipeline.config import Shot, parse_shot
from pipeline.io.simframes import ShotPaths, write_droplets, write_surface_maps, write_trail
from pipeline.sim.surface import build_surface
from pipeline.testing.refcases import place_droplets

RES = (160, 90)
# Drop 7 runs down and across a flat wall (not at constant speed, so a frame off shows); drop 9
# stays; drop 11 is born in frame 3.
TRACKS = {
    7: [(0.40, 0.62), (0.44, 0.55), (0.50, 0.45), (0.52, 0.41)],
    9: [(0.72, 0.30)] * 4,
    11: [None, None, (0.25, 0.35), (0.25, 0.33)],
}
RADII = {7: 0.012, 9: 0.01, 11: 0.009}


def wall_shot(**render) -> Shot:
    return parse_shot({
        "shot": {"name": "comp", "frames": 4, "seed": 1},
        "surface": {"texture": "brick", "size": [0.2, 0.2], "tilt": 90},
        "trail": {"resolution": 64},
        "render": {"resolution": list(RES), "spp": 2, **render},
    })


def write_tracks(root: Path, shot: Shot) -> ShotPaths:
    paths = ShotPaths(root)
    write_surface_maps(paths, build_surface(shot.surface).maps())
    for f in range(4):
        ids = [i for i in TRACKS if TRACKS[i][f] is not None]
        table = place_droplets(shot, [TRACKS[i][f] for i in ids], [RADII[i] for i in ids])
        table["id"] = np.asarray(ids, np.int64)
        write_droplets(paths.droplets(f + 1), **table)
        write_trail(paths.trail(f + 1), np.zeros((64, 64), np.float32))
    return paths


def render(shot: Shot, paths: ShotPaths, frames, variant: str) -> dict[int, dict[str, np.ndarray]]:
    from pipeline.render.loop import render_shot

    render_shot(shot, paths, frames, variant, overwrite=True)
    out = {}
    for f in frames:
        with OpenEXR.File(str(paths.frame(shot.shot.name, f)), separate_channels=True) as exr:
            out[f] = {k: np.array(v.pixels) for k, v in exr.channels().items()} | {"header": dict(exr.header())}
    return out


def pinhole(shot: Shot, world: np.ndarray) -> np.ndarray:
    """Pixel (x right, y down) of a world point for the default camera on a wall at tilt 90: on
    the surface normal (-y) at the distance that fits (or fills the frame with) the surface,
    looking at the origin, up +z."""
    width, height = shot.render.resolution
    tan_x = math.tan(math.radians(shot.camera.fov) / 2)
    tan_y = tan_x * height / width
    w, h = shot.surface.size
    if shot.camera.framing == "fill":
        distance = min(w / 2 / tan_x, h / 2 / tan_y) / 1.06
    else:
        distance = 1.06 * max(w / 2 / tan_x, h / 2 / tan_y)
    rel = np.asarray(world, np.float64) - np.array([0.0, -distance, 0.0])
    depth = rel[1]  # along the view (+y)
    return np.array([width / 2 * (1 + rel[0] / (depth * tan_x)), height / 2 * (1 - rel[2] / (depth * tan_y))])


# --- motion vectors -----------------------------------------------------------------------------


def motion_errors(shot: Shot, frame: dict[str, np.ndarray], f: int) -> list[str]:
    """Where the frame's vectors disagree with the tracks projected here (0.25 px at a drop's
    centre, 1e-6 on the wall and on the still drop, zero for a drop born or gone)."""
    wrong = []

    def world(i, g):
        return place_droplets(shot, [TRACKS[i][g - 1]], [RADII[i]])["position"][0]

    for i in TRACKS:
        if TRACKS[i][f - 1] is None:
            continue
        here = pinhole(shot, world(i, f))
        x, y = (int(c) for c in here)
        for name, g in (("forward", f + 1), ("backward", f - 1)):
            there = TRACKS[i][g - 1] if 1 <= g <= 4 else None
            expected = np.zeros(2) if there is None else (pinhole(shot, world(i, g)) - here) * [1, -1]
            got = np.array([frame[f"{name}.u"][y, x], frame[f"{name}.v"][y, x]])
            if np.abs(got - expected).max() > 0.25:
                wrong.append(f"drop {i} {name}: {got} != {expected}")
    wall = (slice(8, 12), slice(RES[0] // 2 - 8, RES[0] // 2 + 8))  # top middle: the wall, no drop near
    for name in ("forward.u", "forward.v", "backward.u", "backward.v"):
        if np.abs(frame[name][wall]).max() > 1e-6:
            wrong.append(f"wall {name} not zero")
    return wrong


@pytest.fixture
def tracks(tmp_path) -> tuple[Shot, ShotPaths]:
    shot = wall_shot(motion_vectors=True)
    return shot, write_tracks(tmp_path / "sim", shot)


def test_motion_vectors_follow_the_projected_tracks(render_variant, tracks):
    shot, paths = tracks
    frames = render(shot, paths, [1, 2, 3, 4], render_variant)
    for f, frame in frames.items():
        assert frame["forward.u"].dtype == np.float32
        assert motion_errors(shot, frame, f) == [], f"frame {f}"
    # Drop 7 moves several pixels a frame: the check above is not passing on zeros.
    assert np.abs(frames[2]["forward.u"]).max() > 2 and np.abs(frames[2]["backward.v"]).max() > 2


def test_motion_check_rejects_a_wrong_sign_and_a_frame_off(render_variant, tracks, monkeypatch):
    import pipeline.io.simframes as simframes
    import pipeline.render.motion as motion

    shot, paths = tracks
    real = motion.displacements
    monkeypatch.setattr(motion, "displacements", lambda *a: -real(*a))
    assert motion_errors(shot, render(shot, paths, [2], render_variant)[2], 2)
    monkeypatch.setattr(motion, "displacements", real)
    read = simframes.read_droplets
    # A frame off: the vectors of frame 2 made from frames 1 and 4 instead of 1 and 3.
    monkeypatch.setattr(simframes, "read_droplets", lambda p: read(paths.droplets(4) if p == paths.droplets(3) else p))
    assert motion_errors(shot, render(shot, paths, [2], render_variant)[2], 2)


# --- Cryptomatte: the specification's decoding, written here -----------------------------------


def spec_id(name: str) -> float:
    """Cryptomatte 1.1: MurmurHash3_32 (seed 0) of the name; an exponent of all zeros or all ones
    has its lowest bit flipped; the 32 bits read as a float."""
    bits = mmh3.hash(name, 0, signed=False)
    if ((bits >> 23) & 255) in (0, 255):
        bits ^= 1 << 23
    return float(np.array([bits], np.uint32).view(np.float32)[0])


def spec_matte(frame: dict[str, np.ndarray], name: str) -> np.ndarray:
    """Sum of the coverages of every rank whose id is the name's."""
    target = np.float32(spec_id(name))
    matte = np.zeros_like(frame["CryptoObject00.R"])
    for level in range(3):
        for id_ch, cov_ch in (("R", "G"), ("B", "A")):
            ids = frame[f"CryptoObject{level:02d}.{id_ch}"]
            matte += np.where(ids == target, frame[f"CryptoObject{level:02d}.{cov_ch}"], 0.0)
    return matte


def crypto_errors(shot: Shot, frame: dict[str, np.ndarray], f: int) -> list[str]:
    wrong = []
    header = frame["header"]
    key = f"{mmh3.hash('CryptoObject', 0, signed=False):08x}"[:7]
    if header.get(f"cryptomatte/{key}/name") != "CryptoObject":
        return [f"no cryptomatte/{key}/name"]
    manifest = json.loads(header[f"cryptomatte/{key}/manifest"])
    live = [i for i in TRACKS if TRACKS[i][f - 1] is not None]
    names = {f"drop_{i}" for i in live} | {"surface"}
    if set(manifest) != names:
        wrong.append(f"manifest names {sorted(manifest)}")
    for name, hexid in manifest.items():
        if np.array([int(hexid, 16)], np.uint32).view(np.float32)[0] != np.float32(spec_id(name)):
            wrong.append(f"manifest id of {name}")
    covs = np.stack([frame[f"CryptoObject{r // 2:02d}.{'GA'[r % 2]}"] for r in range(6)], axis=-1)
    if (np.diff(covs, axis=-1) > 0).any():
        wrong.append("ranks not sorted by coverage")
    drops = np.zeros_like(covs[..., 0])
    for i in live:
        matte = spec_matte(frame, f"drop_{i}")
        drops += matte
        x, y = (int(c) for c in pinhole(shot, place_droplets(shot, [TRACKS[i][f - 1]], [RADII[i]])["position"][0]))
        if matte[y, x] != 1.0:
            wrong.append(f"drop_{i} matte {matte[y, x]} at its centre")
        # Isolated: nothing of it beyond its own footprint (its contact radius on screen, a margin
        # for the cap's height and a pixel's samples).
        foot = place_droplets(shot, [TRACKS[i][f - 1]], [RADII[i]])["position"][0]
        reach = 1.3 * np.linalg.norm(pinhole(shot, foot + [RADII[i], 0, 0]) - pinhole(shot, foot)) + 1.5
        yy, xx = np.mgrid[: RES[1], : RES[0]]
        if (matte[(xx + 0.5 - x) ** 2 + (yy + 0.5 - y) ** 2 > reach**2] > 0).any():
            wrong.append(f"drop_{i} matte outside its footprint")
    # All drops together are the drop mask, up to the two passes' sampling (4x4 against 2x2).
    mask = frame["droplet.Y"].astype(np.float32)
    if abs(drops.sum() - mask.sum()) > 0.05 * mask.sum() or np.abs(drops - mask).mean() > 0.01:
        wrong.append(f"drops {drops.sum():.2f} against the mask {mask.sum():.2f}")
    surface = spec_matte(frame, "surface")
    if abs((surface + drops).mean() - 1.0) > 1e-6 or surface[8, RES[0] // 2] != 1.0:
        wrong.append("surface + drops do not cover the frame")
    return wrong


@pytest.fixture
def crypto(tmp_path) -> tuple[Shot, ShotPaths]:
    shot = wall_shot(cryptomatte=True, aovs=True)
    shot = shot.with_overrides("camera", framing="fill")  # the wall fills the frame
    return shot, write_tracks(tmp_path / "sim", shot)


def test_cryptomatte_decodes_to_each_drop_and_the_mask(render_variant, crypto, tmp_path):
    shot, paths = crypto
    frames = render(shot, paths, [1, 3], render_variant)
    for f, frame in frames.items():
        assert frame["CryptoObject00.R"].dtype == np.float32 and frame["R"].dtype == np.float16
        assert crypto_errors(shot, frame, f) == [], f"frame {f}"

    # A maintained decoder reads the same mattes.
    import cryptomatte_api

    layer = cryptomatte_api.Cryptomatte.load(str(paths.frame("comp", 3)))[0]
    theirs = layer.masks()
    assert set(theirs) == {"drop_7", "drop_9", "drop_11", "surface"}
    for name, matte in theirs.items():
        np.testing.assert_allclose(matte, spec_matte(frames[3], name), atol=1e-6)

    # oiiotool lists the layers and the metadata.
    if shutil.which("oiiotool"):
        info = subprocess.run(["oiiotool", "--info", "-v", str(paths.frame("comp", 3))], capture_output=True,
                              text=True, check=True).stdout
        assert "CryptoObject02.A (float)" in info and "cryptomatte/" in info and '"drop_11"' in info


def test_cryptomatte_check_rejects_a_wrong_name_and_unsorted_ranks(render_variant, crypto, monkeypatch):
    import pipeline.render.cryptomatte as cm

    shot, paths = crypto
    real_id, real_rank = cm.id_float, cm.rank_samples
    monkeypatch.setattr(cm, "id_float", lambda name: real_id(name.replace("_", "")))  # hashes "drop7"
    assert crypto_errors(shot, render(shot, paths, [3], render_variant)[3], 3)
    monkeypatch.setattr(cm, "id_float", real_id)

    def unsorted(labels, ranks=cm.RANKS):
        label, cov = real_rank(labels, ranks)
        return label[..., ::-1].copy(), cov[..., ::-1].copy()

    monkeypatch.setattr(cm, "rank_samples", unsorted)
    assert "ranks not sorted by coverage" in crypto_errors(shot, render(shot, paths, [3], render_variant)[3], 3)


def test_rank_samples_counts_a_pixels_samples():
    from pipeline.render.cryptomatte import rank_samples

    labels = np.array([[[3, 3, 1, -1], [2, 2, 2, 2]]], np.int32)
    label, cov = rank_samples(labels, 3)
    assert label.tolist() == [[[3, 1, -1], [2, -1, -1]]]
    assert cov.tolist() == [[[0.5, 0.25, 0.0], [1.0, 0.0, 0.0]]]


# --- depth --------------------------------------------------------------------------------------


def test_z_is_planar_and_ray_depth_is_kept_when_asked(render_variant, tmp_path):
    shot = wall_shot(aovs=True, ray_depth=True).with_overrides("camera", framing="fill")
    paths = write_tracks(tmp_path / "sim", shot)
    frame = render(shot, paths, [1], render_variant)[1]
    assert frame["header"]["depthConvention"] == "planar"
    z, t = frame["Z"], frame["depth.T"]
    from scipy.ndimage import binary_dilation

    # The wall away from the drops (the 2x2 mask misses some of a drop's edge pixels: dilate it).
    wall = np.isfinite(z) & ~binary_dilation(frame["droplet.Y"] > 0, iterations=3)
    assert wall.sum() > 0.9 * z.size
    # A flat wall facing the camera: planar depth is one distance everywhere, the ray distance
    # grows towards the corners (1 / cos of the ray's angle to the view axis). Tolerance: at 2 spp
    # a pixel's samples fall anywhere in it, and t changes by up to 0.16% of itself across a pixel.
    assert np.ptp(z[wall]) < 3e-3 * z[wall].mean()
    assert t[0, 0] > 1.05 * z[0, 0]
    assert not np.ptp(t[wall]) < 3e-3 * t[wall].mean()  # the same check rejects the ray distance


def test_the_estimates_count_the_passes_channels_and_the_id_pass(tmp_path):
    from pipeline.render.idpass import ID_BYTES_PER_SAMPLE, ID_SUBSAMPLES
    from pipeline.resources import RENDER_BYTES_PER_PIXEL_CHANNEL, frame_bytes, render_estimate

    plain = wall_shot()
    both = wall_shot(motion_vectors=True, cryptomatte=True)
    pixels = RES[0] * RES[1]
    extra = render_estimate(both).memory - render_estimate(plain).memory
    assert extra == pixels * (16 * RENDER_BYTES_PER_PIXEL_CHANNEL + ID_SUBSAMPLES**2 * ID_BYTES_PER_SAMPLE)
    assert frame_bytes(both) - frame_bytes(plain) == pixels * 16 * 4  # 4 vectors + 12 Cryptomatte, float32
    assert plain.render_key("s") != both.render_key("s") != wall_shot(cryptomatte=True).render_key("s")


def test_the_passes_are_refused_in_the_scalar_variant_in_one_line(tmp_path, capsys):
    from pipeline.cli import main

    shot = tmp_path / "s.toml"
    shot.write_text('[shot]\nname = "s"\nframes = 2\n[surface]\ntexture = "brick"\nsize = [0.2, 0.2]\n'
                    '[droplets]\ncount = 2\n[trail]\nresolution = 64\n')
    args = ["render", str(shot), "--out", str(tmp_path / "o"), "--variant", "scalar", "--resolution", "32x18"]
    assert main([*args, "--cryptomatte"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "render.cryptomatte" in err and "scalar" in err
    assert not (tmp_path / "o" / "frames").exists()


@pytest.mark.parametrize("geometry", ["caps", "spheres", "mesh"])
def test_the_id_pass_names_the_drop_each_sample_sees_in_every_geometry(render_variant, tmp_path, geometry):
    from pipeline.render.idpass import SURFACE, trace_primary
    from pipeline.render.loop import ShotRenderer

    shot = wall_shot(droplet_geometry=geometry)
    paths = write_tracks(tmp_path / "sim", shot)
    renderer = ShotRenderer(shot, paths, [3], render_variant)
    renderer.update(3)
    labels = trace_primary(renderer.scene, False, renderer.updater.faces_per_drop).labels()
    live = [i for i in TRACKS if TRACKS[i][2] is not None]  # pool slots in table order: 7, 9, 11
    for slot, i in enumerate(live):
        foot = place_droplets(shot, [TRACKS[i][2]], [RADII[i]])["position"][0]
        x, y = (int(c) for c in pinhole(shot, foot))
        assert (labels[y, x] == slot).all(), f"{geometry}: drop {i} at its centre"
    assert (labels[10, RES[0] // 2] == SURFACE).all()
    assert set(np.unique(labels)) == {-1, SURFACE, 0, 1, 2}  # -1: beside the wall (fit framing)
