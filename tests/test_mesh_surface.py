"""`shape = "mesh"` (docs/curved.md): a mesh file the chart cannot be built from is refused in one
line naming the file and the key; a fine triangle mesh of a lying cylinder (an open patch over
3/4 of the circle, which does not wrap, and a closed tube, which does) gives the analytic
cylinder's field and moves drops as the analytic cylinder does; a sphere cap checks the metric
and curvature on a sheared chart; a drop that runs past the patch's edge leaves as off the edge."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from pipeline.config import ShotError, load_shot, parse_shot
from pipeline.sim.models.paper import Simulation as PaperSimulation
from pipeline.sim.models.physical import PhysicalSimulation
from pipeline.sim.simulation import FATE_OFF_EDGE, FIELD_CHANNELS, chart_field
from pipeline.sim.surface import build_surface
from pipeline.surfaces import surface_kind

RADIUS = 0.02
LENGTH = 0.2
PHI0, PHI1 = math.pi / 4, 7 * math.pi / 4  # the patch: from the back-top round the front to the back-bottom
QUIET = {"model": "physical", "material": "glass", "wetting": False, "pearls": False, "merging": False,
         "trail_attraction": 0.0, "wet_retention": 0.0, "pinning_field": False}


def cylinder_patch(around: int = 384, along: int = 8, phi0: float = PHI0, phi1: float = PHI1) -> trimesh.Trimesh:
    """The lying cylinder of the `cylinder` kind (axis world +x, phi from +y towards +z) over
    phi0..phi1, u = (phi - phi0) / (phi1 - phi0) and v along the axis, exact radial normals."""
    phi = np.linspace(phi0, phi1, around + 1)
    s = np.linspace(-LENGTH / 2, LENGTH / 2, along + 1)
    pp, ss = np.meshgrid(phi, s)
    radial = np.stack([np.zeros_like(pp), np.cos(pp), np.sin(pp)], axis=-1).reshape(-1, 3)
    positions = RADIUS * radial + np.stack([ss.ravel(), 0 * ss.ravel(), 0 * ss.ravel()], -1)
    if phi1 - phi0 >= 2 * math.pi - 1e-12:  # closed: the seam's vertices one point (as a file writes them)
        positions.reshape(along + 1, around + 1, 3)[:, -1] = positions.reshape(along + 1, around + 1, 3)[:, 0]
    uv = np.stack([((pp - phi0) / (phi1 - phi0)).ravel(), ((ss + LENGTH / 2) / LENGTH).ravel()], -1)
    cols = around + 1
    r, c = np.meshgrid(np.arange(along), np.arange(around), indexing="ij")
    a = (r * cols + c).ravel()
    b, d, e = a + 1, a + cols, a + cols + 1
    faces = np.concatenate([np.stack([a, b, e], -1), np.stack([a, e, d], -1)])
    mesh = trimesh.Trimesh(positions, faces, process=False, visual=trimesh.visual.TextureVisuals(uv=uv))
    mesh.vertex_normals = radial
    return mesh


def with_faces(mesh: trimesh.Trimesh, faces: np.ndarray) -> trimesh.Trimesh:
    """The same vertices, UVs and normals with other faces."""
    out = trimesh.Trimesh(mesh.vertices, faces, process=False, visual=trimesh.visual.TextureVisuals(uv=mesh.visual.uv))
    out.vertex_normals = mesh.vertex_normals
    return out


def write(mesh: trimesh.Trimesh, folder: Path, name: str = "patch.obj") -> Path:
    """An OBJ of the mesh's vertices, UVs, vertex normals (as given, not recomputed) and faces."""
    path = folder / name
    fmt = lambda tag, rows: "".join(f"{tag} " + " ".join(repr(float(x)) for x in row) + "\n" for row in rows)  # noqa: E731
    faces = "".join("f " + " ".join(f"{i + 1}/{i + 1}/{i + 1}" for i in face) + "\n" for face in mesh.faces)
    path.write_text(fmt("v", mesh.vertices) + fmt("vt", mesh.visual.uv) + fmt("vn", mesh.vertex_normals) + faces)
    return path


def shot_data(shape: str, mesh: str | None = None, droplets=None, physics=None, model_keys=None) -> dict:
    surface = {"shape": shape, "texture": "flat", "resolution": 64}
    if shape == "cylinder":
        surface.update(radius=RADIUS, length=LENGTH, tilt=0)
    else:
        surface["mesh"] = mesh
    return {
        "shot": {"frames": 24, "fps": 60, "substeps": 20},
        "surface": surface,
        "droplets": {"count": 1, "radius": [0.003, 0.003], "contact_angle": 70, **(droplets or {})},
        "physics": {**QUIET, **(physics or {})},
        "trail": {"resolution": 256},
    }


@pytest.fixture(scope="module")
def patch_file(tmp_path_factory) -> Path:
    return write(cylinder_patch(), tmp_path_factory.mktemp("mesh"))


def mesh_u(phi):
    return (np.asarray(phi) - PHI0) / (PHI1 - PHI0)


def cylinder_u(phi):
    return np.asarray(phi) / (2 * math.pi)


# --- refusals: one line naming the file and the key ------------------------------------------------


def refused(tmp_path: Path, mesh_path: str) -> str:
    shot = tmp_path / "shot.toml"
    shot.write_text(f'[surface]\nshape = "mesh"\nmesh = "{mesh_path}"\n')
    with pytest.raises(ShotError) as err:
        load_shot(shot)
    message = str(err.value)
    assert "\n" not in message and message.startswith(f"{shot}: surface.mesh: "), message
    return message


def test_a_missing_mesh_file_is_refused(tmp_path):
    assert "nowhere.obj not found" in refused(tmp_path, "nowhere.obj")


def test_a_mesh_shot_without_its_mesh_is_refused():
    with pytest.raises(ShotError, match=r"^x.toml: surface.mesh: is required for shape = \"mesh\""):
        parse_shot({"surface": {"shape": "mesh"}}, "x.toml")


def test_a_mesh_without_uvs_is_refused(tmp_path):
    trimesh.creation.box().export(tmp_path / "box.ply")
    assert "box.ply has no UVs" in refused(tmp_path, "box.ply")


def test_a_mesh_with_overlapping_uvs_is_refused(tmp_path):
    mesh = cylinder_patch(48, 2)
    mesh.visual.uv[:, 0] = 0.5 + 0.5 * np.sin(2 * math.pi * mesh.visual.uv[:, 0])  # folded back on itself
    write(mesh, tmp_path, "folded.obj")
    message = refused(tmp_path, "folded.obj")
    assert "folded.obj has" in message and ("overlapping UVs" in message or "clockwise" in message), message


def test_a_mesh_with_faces_twice_over_is_refused(tmp_path):
    mesh = cylinder_patch(48, 2)
    write(with_faces(mesh, np.concatenate([mesh.faces, mesh.faces[:4]])), tmp_path, "twice.obj")
    assert "twice.obj has overlapping UVs" in refused(tmp_path, "twice.obj")


def test_a_mesh_with_non_finite_vertices_is_refused(tmp_path):
    (tmp_path / "nan.obj").write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n")
    assert "nan.obj has non-finite vertices" in refused(tmp_path, "nan.obj")


def test_a_mesh_with_uvs_outside_the_unit_square_is_refused(tmp_path):
    (tmp_path / "big.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 2 0\nvt 0 1\nf 1/1 2/2 3/3\n")
    assert "big.obj has UVs outside [0, 1]" in refused(tmp_path, "big.obj")


def test_a_mesh_shot_takes_no_tilt(tmp_path, patch_file):
    shot = tmp_path / "shot.toml"
    shot.write_text(f'[surface]\nshape = "mesh"\nmesh = "{patch_file}"\ntilt = 30\n')
    with pytest.raises(ShotError, match=r"surface\.tilt: not read by shape \"mesh\""):
        load_shot(shot)


# --- the mesh cylinder against the analytic one -------------------------------------------------


def test_the_chart_of_a_mesh_cylinder_is_its_true_size_and_centred(patch_file):
    kind = surface_kind(parse_shot(shot_data("mesh", str(patch_file))).surface)
    w, h = kind.size
    assert w == pytest.approx(RADIUS * (PHI1 - PHI0), rel=1e-4) and h == pytest.approx(LENGTH, rel=1e-9)
    positions = kind.triangles()[0]
    assert np.allclose(positions.min(0) + positions.max(0), 0.0)
    j = kind.metric(np.random.default_rng(1).uniform(0.05, 0.95, (200, 2)))
    assert np.allclose(j, [1.0, 0.0, 1.0], atol=2e-4), np.abs(j - [1, 0, 1]).max(axis=0)


@pytest.mark.parametrize("suffix", ["glb", "ply"])
def test_a_mesh_reads_from_gltf_and_ply_as_from_obj(tmp_path, suffix):
    from pipeline.surfaces.mesh import load_mesh

    mesh = cylinder_patch(96, 4)
    mesh.export(tmp_path / f"patch.{suffix}")
    other, obj = load_mesh(tmp_path / f"patch.{suffix}"), load_mesh(write(mesh, tmp_path))
    assert np.allclose(other.size, obj.size, rtol=1e-6) and len(other.faces) == len(obj.faces)


def test_the_field_of_a_mesh_cylinder_is_the_analytic_field(patch_file):
    mesh_shot = parse_shot(shot_data("mesh", str(patch_file)))
    cyl_shot = parse_shot(shot_data("cylinder"))
    field = chart_field(mesh_shot, wind=(1.0, 0.0, 2.0))
    rows, cols = field.shape[:2]
    u = (np.arange(cols) + 0.5) / cols
    v = 1.0 - (np.arange(rows) + 0.5) / rows
    uu, vv = np.meshgrid(u, v)
    phi = PHI0 + uu.ravel() * (PHI1 - PHI0)
    cyl = surface_kind(cyl_shot.surface)
    x_axis, v_axis, normal = cyl.axes(np.stack([cylinder_u(phi), vv.ravel()], -1))
    g = np.asarray(cyl_shot.physics.gravity)
    wind = np.array([1.0, 0.0, 2.0])
    exact = np.stack([x_axis @ g, v_axis @ g, normal @ g, x_axis @ wind, v_axis @ wind], -1)
    got = field.reshape(-1, len(FIELD_CHANNELS))
    assert np.abs(got[:, :5] - exact).max() < 2e-3 * 9.81  # the faceting: a 0.2 degree chord
    assert np.abs(got[:, 5] - 1.0 / RADIUS).max() < 1e-3 / RADIUS and np.abs(got[:, 6:8]).max() < 1e-6 / RADIUS
    assert (got[:, FIELD_CHANNELS.index("on")] == 1.0).all()  # the patch covers its whole chart
    # Points: the analytic ones, moved by the patch's bounding-box centre, to the faceting's sagitta.
    uv_cyl = np.stack([cylinder_u(phi), vv.ravel()], -1)
    shift = np.array([0.0, RADIUS * (1 + math.cos(PHI0)) / 2 - RADIUS * math.cos(PHI0), 0.0])
    mesh_kind = surface_kind(mesh_shot.surface)
    moved = mesh_kind.point(np.stack([uu.ravel(), vv.ravel()], -1)) - (cyl.point(uv_cyl) + shift)
    assert np.abs(moved).max() < 1e-6, np.abs(moved).max()


def test_on_a_sphere_cap_the_metric_is_the_first_form_and_the_curvature_that_over_r(tmp_path):
    """A chart that is not isometric (a sphere cap over its tangent plane's square): the metric
    J gives the first fundamental form g = J^T J of P(x, y), and a sphere's second form, in the
    orthonormal frame the kernels use, is the identity over R (in chart metres it is g / R)."""
    r, half, n = 0.1, 0.05, 128
    x, y = np.meshgrid(np.linspace(-half, half, n + 1), np.linspace(-half, half, n + 1))
    z = np.sqrt(r * r - x * x - y * y)
    points = np.stack([x, y, z], -1).reshape(-1, 3)
    uv = np.stack([(x.ravel() + half) / (2 * half), (y.ravel() + half) / (2 * half)], -1)
    a = (np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]).ravel()
    faces = np.concatenate([np.stack([a, a + 1, a + n + 2], -1), np.stack([a, a + n + 2, a + n + 1], -1)])
    mesh = trimesh.Trimesh(points, faces, process=False, visual=trimesh.visual.TextureVisuals(uv=uv))
    mesh.vertex_normals = points / r
    shot = parse_shot(shot_data("mesh", str(write(mesh, tmp_path, "cap.obj"))))
    kind = surface_kind(shot.surface)
    w, h = kind.size
    q = np.random.default_rng(3).uniform(0.02, 0.98, (300, 2))
    px, py = 2 * half * q[:, 0] - half, 2 * half * q[:, 1] - half
    pz = np.sqrt(r * r - px * px - py * py)
    dx = 2 * half / w * np.stack([np.ones_like(px), 0 * px, -px / pz], -1)  # dP/dx, exact
    dy = 2 * half / h * np.stack([0 * px, np.ones_like(px), -py / pz], -1)
    g = np.stack([np.sum(dx * dx, -1), np.sum(dx * dy, -1), np.sum(dy * dy, -1)], -1)
    j = kind.metric(q)
    from_j = np.stack([j[:, 0] ** 2, j[:, 0] * j[:, 1], j[:, 1] ** 2 + j[:, 2] ** 2], -1)
    assert np.abs(from_j - g).max() < 1e-2, np.abs(from_j - g).max()  # first order in the faces (0.8 mm)
    assert np.abs(g[:, 1]).max() > 0.05  # the chart really is sheared here
    umbilic = np.tile([1.0, 0.0, 1.0], (len(q), 1))
    assert np.abs(kind.curvature(q) * r - umbilic).max() < 1e-2, np.abs(kind.curvature(q) * r - umbilic).max()


def place(sim, uv) -> None:
    s = sim.state
    uv = np.asarray(uv, dtype=np.float64)
    s.x[:] = uv[:, 0] * sim.width
    s.y[:] = uv[:, 1] * sim.height
    s.stamp_x[:] = s.x
    s.stamp_y[:] = s.y


def angles(shot, uv, frames, to_phi, cls=PhysicalSimulation):
    sim = cls(shot, build_surface(shot.surface))
    place(sim, uv)
    out = []
    for _ in range(frames):
        t = sim.frame_arrays()
        phi = np.full(len(uv), np.nan)
        live = t["alive"]
        phi[t["id"][live]] = to_phi(t["uv"][live, 0])
        out.append(phi)
        sim.step_frame()
    return np.array(out)


@pytest.mark.parametrize("cls,model", [(PhysicalSimulation, "physical"), (PaperSimulation, "jonsson-hast")])
def test_drops_slide_round_a_mesh_cylinder_as_round_the_analytic_one(patch_file, cls, model):
    phys = QUIET if model == "physical" else {"model": model}
    drops = {"count": 4, "radius": [0.0035, 0.0035]}
    phi0 = np.array([2.0, 2.2, 2.4, 2.6])  # the front-top, sliding round the front to the underside
    v = np.array([0.3, 0.45, 0.55, 0.7])
    mesh = parse_shot(shot_data("mesh", str(patch_file), drops) | {"physics": phys})
    cyl = parse_shot(shot_data("cylinder", None, drops) | {"physics": phys})
    on_mesh = angles(mesh, np.stack([mesh_u(phi0), v], -1), 30, lambda u: PHI0 + u * (PHI1 - PHI0), cls)
    on_cyl = angles(cyl, np.stack([cylinder_u(phi0), v], -1), 30, lambda u: 2 * math.pi * u, cls)
    both = ~np.isnan(on_mesh) & ~np.isnan(on_cyl)
    assert (np.isnan(on_mesh) == np.isnan(on_cyl)).all()  # they let go in the same frame
    assert np.isnan(on_cyl[-1]).all()  # ... all of them, past the equator, within the half second
    moved = np.nanmax(on_cyl, axis=0) - phi0
    assert (moved > 0.3).all(), moved  # each really slid
    # Measured: 8e-5 rad (physical), 4e-6 (paper's) at most; the faceting and the field's texels.
    assert np.abs(on_mesh[both] - on_cyl[both]).max() < 5e-4, np.abs(on_mesh[both] - on_cyl[both]).max()


def test_a_closed_mesh_tube_wraps_and_its_drops_cross_the_seam_as_round_the_analytic_cylinder(tmp_path, patch_file):
    """The whole tube, u = phi / 2 pi as the cylinder's: its seam vertices at u = 0 and 1 are one in
    3D, so u wraps; drops sliding round the back cross the seam (u = 0) and go on at u near 1."""
    tube = write(cylinder_patch(768, 8, 0.0, 2 * math.pi), tmp_path, "tube.obj")
    assert surface_kind(parse_shot(shot_data("mesh", str(tube))).surface).wraps_u
    assert not surface_kind(parse_shot(shot_data("mesh", str(patch_file))).surface).wraps_u
    drops = {"count": 3, "radius": [0.0035, 0.0035]}
    phi0 = np.array([1.1, 0.9, 0.7])  # the back-top: they slide down the back, across phi = 0
    uv = np.stack([cylinder_u(phi0), np.array([0.3, 0.5, 0.7])], -1)
    unwrap = lambda u: np.where(u > 0.6, u - 1.0, u) * 2 * math.pi  # noqa: E731
    held = {**QUIET, "detachment": False}  # held on past the equator, round to the seam
    on_mesh = angles(parse_shot(shot_data("mesh", str(tube), drops, held)), uv, 30, unwrap)
    on_cyl = angles(parse_shot(shot_data("cylinder", None, drops, held)), uv, 30, unwrap)
    assert (np.isnan(on_mesh) == np.isnan(on_cyl)).all()
    assert (np.nanmin(on_cyl, axis=0) < -0.2).all()  # each crossed the seam
    both = ~np.isnan(on_mesh)
    assert np.abs(on_mesh[both] - on_cyl[both]).max() < 5e-4, np.abs(on_mesh[both] - on_cyl[both]).max()


def turned_uv(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The same mesh with its UVs turned a quarter turn, (u, v) -> (1 - v, u): a rotation, so the
    chart keeps its orientation; a tube's seam at u = 0 and 1 becomes one at v = 0 and 1."""
    uv = np.asarray(mesh.visual.uv)
    out = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False,
                          visual=trimesh.visual.TextureVisuals(uv=np.stack([1.0 - uv[:, 1], uv[:, 0]], -1)))
    out.vertex_normals = mesh.vertex_normals
    return out


@pytest.mark.parametrize("slanted", [False, True])
def test_a_mesh_tube_whose_v_wraps_carries_its_drops_across_the_seam_as_the_one_whose_u_does(tmp_path, slanted):
    """The closed tube with its UVs turned, v = phi / 2 pi round it and u along it: v wraps (and u
    does not); drops sliding round the back cross the seam at v = 0 and go on at v near 1 with their
    ids, as on the tube whose u wraps; drops beside the seam merge across it. Slanted (u squeezed
    towards one end: no longer isometric) it takes the metric path and does the same."""
    mesh = cylinder_patch(768, 8, 0.0, 2 * math.pi)
    tube = write(mesh, tmp_path, "tube.obj")
    turned = turned_uv(mesh)
    if slanted:
        uv = np.asarray(turned.visual.uv)
        turned.visual.uv[:, 0] = uv[:, 0] * (0.8 + 0.2 * uv[:, 0])
    along_v = write(turned, tmp_path, "along_v.obj")
    kind = surface_kind(parse_shot(shot_data("mesh", str(along_v))).surface)
    assert kind.wraps_v and not kind.wraps_u and kind.developable == (not slanted)
    drops = {"count": 3, "radius": [0.0035, 0.0035]}
    phi0 = np.array([1.1, 0.9, 0.7])  # the back-top: they slide down the back, across phi = 0
    along = np.array([0.3, 0.5, 0.7])
    held = {**QUIET, "detachment": False}
    unwrap = lambda w: np.where(w > 0.6, w - 1.0, w) * 2 * math.pi  # noqa: E731
    on_u = angles(parse_shot(shot_data("mesh", str(tube), drops, held)), np.stack([cylinder_u(phi0), along], -1),
                  30, unwrap)
    shot = parse_shot(shot_data("mesh", str(along_v), drops, held))
    sim = PhysicalSimulation(shot, build_surface(shot.surface))
    u0 = 1.0 - along
    if slanted:
        u0 = u0 * (0.8 + 0.2 * u0)
    place(sim, np.stack([u0, cylinder_u(phi0)], -1))
    on_v = []
    for _ in range(30):
        t = sim.frame_arrays()
        phi = np.full(3, np.nan)
        phi[t["id"][t["alive"]]] = unwrap(t["uv"][t["alive"], 1])
        on_v.append(phi)
        sim.step_frame()
    on_v = np.array(on_v)
    assert not np.isnan(on_v).any()  # none left: each kept its id across the seam
    assert (np.nanmin(on_u, axis=0) < -0.2).all() and (np.min(on_v, axis=0) < -0.2).all()  # each crossed
    assert np.abs(on_v - on_u).max() < 2e-3, np.abs(on_v - on_u).max()
    # Two drops either side of the seam, 1.8 contact radii apart round the tube, merge into one.
    sim = PhysicalSimulation(parse_shot(shot_data("mesh", str(along_v), {"count": 2, "radius": [0.003, 0.003]},
                                                  {**held, "merging": True})), build_surface(shot.surface))
    gap = 0.9 * 0.003 / sim.height
    place(sim, [[0.5, gap], [0.5, 1.0 - gap]])
    sim.step_frame()
    assert int(np.sum(sim.frame_arrays()["alive"])) == 1


def test_a_mesh_torus_wraps_both_ways(tmp_path):
    """A torus cut open along both seams (its seam vertices doubled): u and v both wrap."""
    n, m, big, small = 48, 24, 0.1, 0.03
    a, b = np.meshgrid(np.linspace(0, 2 * math.pi, n + 1), np.linspace(0, 2 * math.pi, m + 1))
    ring = np.stack([np.cos(a), np.sin(a), 0 * a], -1)
    normal = np.cos(b)[..., None] * ring + np.sin(b)[..., None] * np.array([0.0, 0.0, 1.0])
    positions = big * ring + small * normal
    positions[:, -1], positions[-1] = positions[:, 0], positions[0]  # the seams: one point each
    uv = np.stack([a / (2 * math.pi), b / (2 * math.pi)], -1).reshape(-1, 2)
    cols = n + 1
    r, c = np.meshgrid(np.arange(m), np.arange(n), indexing="ij")
    k = (r * cols + c).ravel()
    faces = np.concatenate([np.stack([k, k + 1, k + cols + 1], -1), np.stack([k, k + cols + 1, k + cols], -1)])
    torus = trimesh.Trimesh(positions.reshape(-1, 3), faces, process=False,
                            visual=trimesh.visual.TextureVisuals(uv=uv))
    torus.vertex_normals = normal.reshape(-1, 3)
    kind = surface_kind(parse_shot(shot_data("mesh", str(write(torus, tmp_path, "torus.obj")))).surface)
    assert kind.wraps_u and kind.wraps_v


def test_a_drop_running_past_the_edge_of_the_mesh_leaves_off_the_edge(tmp_path):
    # The patch over the front only: a drop sliding round runs off its edge at phi = 0.85 pi, above the equator.
    mesh = cylinder_patch(96, 4)
    keep = mesh.visual.uv[mesh.faces].max(axis=1)[:, 0] <= 0.4 + 1e-9
    path = write(with_faces(mesh, mesh.faces[keep]), tmp_path, "front.obj")
    shot = parse_shot(shot_data("mesh", str(path)))
    kind = surface_kind(shot.surface)
    assert not kind.on_surface([[0.5, 0.5]])[0] and kind.on_surface([[0.3, 0.5]])[0]
    sim = PhysicalSimulation(shot, build_surface(shot.surface))
    place(sim, [[mesh_u(2.0), 0.5]])
    fates = []
    for _ in range(40):
        sim.step_frame()
        if sim.retired is not None:
            fates += list(sim.retired.fate)
    assert fates == [FATE_OFF_EDGE]


# --- the shipped bonnet ---------------------------------------------------------------------------

ROOT = Path(__file__).resolve().parents[1]


def test_the_shipped_bonnet_is_what_its_script_writes_and_its_chart_is_near_isometric(tmp_path):
    import runpy

    script = runpy.run_path(str(ROOT / "scenes" / "meshes" / "make_bonnet.py"))
    script["write_obj"](tmp_path / "bonnet.obj", *script["bonnet"]())
    assert (tmp_path / "bonnet.obj").read_bytes() == (ROOT / "scenes" / "meshes" / "bonnet.obj").read_bytes()
    shot = load_shot(ROOT / "scenes" / "bonnet.toml")
    kind = surface_kind(shot.surface)
    w, h = kind.size
    assert 1.2 < w < 1.21 and 1.0 < h < 1.01  # the crown's arc over the 1.2 x 1.0 m sheet
    j = kind.metric(np.random.default_rng(2).uniform(0.0, 1.0, (500, 2)))
    assert np.abs(j[:, [0, 2]] - 1.0).max() < 1e-3 and np.abs(j[:, 1]).max() < 0.02  # lengths; a little shear
    k = kind.curvature([[0.5, 0.5]])[0]
    assert k[0] > 0 and k[2] > 0  # crowned both ways: convex, the water sits on the outside
    # The default camera looks down the mean normal (from above, in front), image up the slope.
    slope = math.radians(14.0)
    assert kind.default_view_direction() @ [0.0, math.sin(slope), -math.cos(slope)] > 0.999
    assert kind.default_up() @ [0.0, math.cos(slope), math.sin(slope)] > 0.999


def bonnet_shot(**sections):
    import tomllib

    data = tomllib.loads((ROOT / "scenes" / "bonnet.toml").read_text())
    del data["camera"]
    data["surface"]["base_color"] = str(ROOT / "scenes" / data["surface"]["base_color"])  # load_shot's job
    data["render"] = {"resolution": [160, 90], "spp": 2, "sampler": "independent"}
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    return parse_shot(data, ROOT / "scenes" / "bonnet.toml")


def test_the_default_camera_frames_the_bonnet():
    from pipeline.render.camera import camera_placement, look_at_matrix

    shot = bonnet_shot()
    place = camera_placement(shot)
    kind = surface_kind(shot.surface)
    points = kind.triangles()[0]
    m = np.linalg.inv(look_at_matrix(place.origin, place.target, place.up))
    local = points @ m[:3, :3].T + m[:3, 3]
    tan_x = math.tan(math.radians(shot.camera.fov) / 2)
    x = local[:, 0] / local[:, 2] / tan_x
    y = local[:, 1] / local[:, 2] / (tan_x * 90 / 160)
    assert np.all(local[:, 2] > 0)
    assert np.abs(x).max() <= 1 and np.abs(y).max() <= 1  # all of it in the frame
    assert max(np.abs(x).max(), np.abs(y).max()) > 0.8  # and filling it along its longer side


def test_a_mesh_renders_as_its_own_triangles(render_variant):
    import mitsuba as mi

    from pipeline.render.frame import frame_data
    from pipeline.render.scene import SURFACE_ID, load_scene, scene_dict
    from pipeline.testing.refcases import place_droplets

    shot = bonnet_shot(render={"resolution": [64, 36]})
    surface = build_surface(shot.surface)
    table = place_droplets(shot, np.array([[0.5, 0.5]]), np.array([0.004]))
    frame = frame_data(shot, surface, table, np.zeros((64, 64), np.float32))
    scene = load_scene(scene_dict(shot, surface.maps(), frame, 1, aovs=False))
    positions = np.asarray(mi.traverse(scene)[f"{SURFACE_ID}.vertex_positions"]).reshape(-1, 3)
    assert np.allclose(positions, surface_kind(shot.surface).triangles()[0], atol=1e-6)
    image = np.asarray(mi.render(scene, spp=4, seed=1))
    assert image.shape[:2] == (36, 64) and np.isfinite(image).all()
    assert image[12:24, 24:40, :3].mean() > 0.02  # the bonnet fills the middle of the frame


def test_droplets_check_refuses_a_bad_mesh_in_one_line_and_exits_2(tmp_path):
    import subprocess
    import sys

    (tmp_path / "flat.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    shot = tmp_path / "shot.toml"
    shot.write_text('[surface]\nshape = "mesh"\nmesh = "flat.obj"\n')
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    proc = subprocess.run([sys.executable, "-m", "pipeline", "check", str(shot)], capture_output=True, text=True,
                          env=env, cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    reason = f"{tmp_path / 'flat.obj'} has no UVs (texture coordinates): the chart is the mesh's UVs"
    assert proc.stderr.strip().splitlines() == [f"droplets: error: {shot}: surface.mesh: {reason}"], proc.stderr


def test_the_edge_of_a_mesh_is_drawn_by_its_outline_finer_than_its_field(tmp_path):
    """The chart field is sized to the faces (what its lookups cost is its size); where the surface
    ends is the outline's, at OUTLINE_TEXELS on the longer side however coarse the field."""
    from pipeline.sim.sampling import chart_off
    from pipeline.sim.simulation import chart_outline
    from pipeline.surfaces.mesh import OUTLINE_TEXELS, TEXELS_PER_FACE

    mesh = cylinder_patch(24, 4)  # faces 3.9 mm round by 50 mm along: the field's texel a third of 3.9 mm
    keep = mesh.visual.uv[mesh.faces].max(axis=1)[:, 0] <= 0.4
    shot = parse_shot(shot_data("mesh", str(write(with_faces(mesh, mesh.faces[keep]), tmp_path, "front.obj"))))
    kind = surface_kind(shot.surface)
    width, height = kind.size
    assert height / kind.field_shape[0] == pytest.approx(width / 24 / TEXELS_PER_FACE, rel=0.01)
    outline = chart_outline(shot)
    assert outline.shape == kind.outline_shape and max(outline.shape) == OUTLINE_TEXELS
    assert outline.shape[1] > 3 * kind.field_shape[1]
    edge, texel = 9 / 24, 1.0 / outline.shape[1]  # the last face kept; within one field texel of it:
    assert [chart_off(outline, u, 0.5) for u in (edge - 1.5 * texel, edge + 1.5 * texel)] == [False, True]


def test_every_kind_with_an_edge_inside_its_chart_has_an_outline_to_draw_it():
    """`chart_outline` is one texel of `on` for a kind that keeps the base `outline_shape`: a kind
    whose `on_surface` can say no must give its outline a shape, or its drops would never run off."""
    from pipeline.surfaces import KINDS
    from pipeline.surfaces.base import SurfaceKind

    edged = [name for name, kind in KINDS.items() if kind.on_surface is not SurfaceKind.on_surface]
    assert "mesh" in edged
    assert all("outline_shape" in vars(KINDS[name]) for name in edged), edged


def test_an_isometric_chart_takes_the_flat_path_and_a_slanted_one_the_metric(tmp_path):
    """UVs by arc length make a developable chart (chart metres are true: the kernels' flat path);
    slanted UVs or the shipped bonnet's (true to 0.1 %, sheared up to 2 %) move by the metric."""
    from pipeline.bench.sim import bench_shot, mesh_shot, write_wall_mesh

    shot = bench_shot(10)
    flat = surface_kind(mesh_shot(shot, write_wall_mesh(tmp_path / "wall.obj")).surface)
    slanted = surface_kind(mesh_shot(shot, write_wall_mesh(tmp_path / "slanted.obj", shear=0.1)).surface)
    assert flat.developable and not slanted.developable
    assert not surface_kind(bonnet_shot().surface).developable
    j = slanted.metric(np.full((1, 2), 0.5))[0]
    assert abs(j[1]) > 0.04  # the slant is a shear of the chart
