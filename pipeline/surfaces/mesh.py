"""`shape = "mesh"`: water on a triangle mesh with UVs (model.md 1; docs/curved.md).

`mesh` is an OBJ, PLY or glTF/GLB file (read with trimesh), a path relative to the shot file. It
is used in its own units as metres, moved so that its bounding-box centre is the origin (every
shape is centred there); `tilt` is not read (the file says how it lies; the key keeps its default
and is refused when given). The chart is the mesh's own UVs: a drop at (u, v) lies in the face
whose uv triangle holds that point, at its barycentric coordinates, and moving in the chart carries
it across an edge into the neighbouring face of the same UV island. uv outside every triangle is
off the surface: a drop entering it leaves as off the edge. u wraps where the seam's vertices at
u = 0 and u = 1 are one in 3D (a closed tube, `seam_wraps`), v likewise where those at v = 0 and
v = 1 are (a tube whose seam runs along u; both on a torus).

Chart metres: W and H are the uv-area-weighted mean lengths of dP/du and dP/dv, so that the
metric (`metric`) is near the identity on average; on an isometric chart (a developable sheet
unrolled) they are the true distances. The frame at a point of a face is N = the interpolated
vertex normal (normalised), X = the face's dP/du made tangent to N (unit), V = N x X; the curvature
is the second fundamental form of the interpolated normal in chart metres (dN/dx_a . dP/dx_b,
symmetrised). Every lookup is exact barycentric interpolation in the face that holds the point.

Refused, naming the file: no faces, no UVs, non-finite vertices or UVs, UVs outside [0, 1], faces
with no area in uv, faces whose uv turns clockwise seen from the normal side (a mirrored chart),
and two faces covering the same uv (a texel centre of the field grid strictly inside both).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..texels import longer_side_shape, texel_centres
from .base import SurfaceKind, fit_distance

# The chart field's texels along a typical face's shortest edge (the median over the faces, in chart
# metres: long thin faces vary across): the frame, the metric and the curvature are linear or
# constant over a face, so a few texels a face sample them (more only costs the kernels' lookups: a
# field that misses the caches), between FIELD_TEXELS_MIN and OUTLINE_TEXELS on the longer side.
TEXELS_PER_FACE = 3
FIELD_TEXELS_MIN = 64
# Texels of the outline (where the chart is surface) on its longer side: the edge of the surface
# drawn to within a texel, 2 mm on a 1 m sheet, however coarse the field.
OUTLINE_TEXELS = 512
# A texel centre within this barycentric margin of a face counts as inside it (shared edges).
INSIDE_EPS = 1e-9
# Two faces "overlap" where a texel centre lies this far inside both (past shared edges' rounding).
OVERLAP_EPS = 1e-6
# Queries located at once (each holds its cell's candidates: memory).
LOCATE_CHUNK = 1 << 15
# Unused drops are parked this far behind the surface, along the view axis.
PARK_DEPTH = 0.01
# [surface] tilt's default: the only value a mesh shot takes (a saved shot writes it out).
DEFAULT_TILT = 90.0


class MeshError(ValueError):
    """A mesh file the surface cannot be built from (its message: `mesh: <file> <reason>`)."""


@dataclass(frozen=True)
class MeshChart:
    """A mesh read and checked, centred, with the per-face derivatives its lookups use."""

    positions: np.ndarray  # (V, 3) metres, bounding-box centre at the origin
    normals: np.ndarray  # (V, 3) unit vertex normals
    uv: np.ndarray  # (V, 2)
    faces: np.ndarray  # (F, 3) int64
    inverse: np.ndarray  # (F, 2, 2): uv offset from vertex 0 -> barycentrics (b1, b2)
    pu: np.ndarray  # (F, 3) dP/du, metres per unit u
    pv: np.ndarray  # (F, 3) dP/dv
    size: tuple[float, float]  # chart metres W x H
    cells: np.ndarray  # (side, side, K) int32 faces whose uv box touches each uv cell (-1 pad)
    wraps_u: bool  # u = 0 and u = 1 are one seam in 3D (`seam_wraps`)
    wraps_v: bool  # v = 0 and v = 1 likewise (`seam_wraps` along v)


def _fail(path: Path, reason: str) -> MeshError:
    return MeshError(f"mesh: {path} {reason}")


def _read(path: Path):
    import trimesh  # imported here: only mesh shots need it

    if not path.is_file():
        raise _fail(path, "not found")
    try:
        # Not force="mesh", which drops the normals the file gives (recomputing them).
        loaded = trimesh.load(str(path), process=False)
        if isinstance(loaded, trimesh.Scene):  # glTF: its meshes placed by the scene's transforms
            parts = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)]
            loaded = parts[0] if len(parts) == 1 else trimesh.util.concatenate(parts) if parts else None
    except Exception as exc:  # any reader failure means the same to the user
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise _fail(path, f"cannot be read as a mesh: {first}") from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise _fail(path, "has no faces")
    return loaded


@lru_cache(maxsize=8)
def _load(path: str, stamp: tuple[int, int]) -> MeshChart:
    """The checked chart of the mesh file at `path` (cached by path, mtime and size)."""
    del stamp  # part of the cache key only
    p = Path(path)
    mesh = _read(p)
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        raise _fail(p, "has no faces")
    positions = np.asarray(mesh.vertices, dtype=np.float64)
    if not np.isfinite(positions).all():
        raise _fail(p, "has non-finite vertices (NaN or infinite)")
    uv = getattr(getattr(mesh, "visual", None), "uv", None)
    if uv is None or len(uv) != len(positions):
        raise _fail(p, "has no UVs (texture coordinates): the chart is the mesh's UVs")
    uv = np.asarray(uv, dtype=np.float64)[:, :2]
    if not np.isfinite(uv).all():
        raise _fail(p, "has non-finite UVs")
    if uv.min() < 0.0 or uv.max() > 1.0:
        raise _fail(p, f"has UVs outside [0, 1] (from {uv.min():.4g} to {uv.max():.4g})")
    used = np.unique(faces)  # vertices no face uses neither place nor normal anything
    normals = np.array(mesh.vertex_normals, dtype=np.float64)
    lengths = np.linalg.norm(normals[used], axis=-1)
    if not (np.isfinite(normals[used]).all() and (lengths > 0).all()):
        raise _fail(p, "has vertices without a normal (their faces have no area)")
    normals[used] /= lengths[:, None]
    low, high = positions[used].min(axis=0), positions[used].max(axis=0)
    positions = positions - 0.5 * (low + high)

    t = uv[faces]
    m = np.stack([t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]], axis=-1)  # columns: uv edges 1 and 2
    det = m[:, 0, 0] * m[:, 1, 1] - m[:, 0, 1] * m[:, 1, 0]
    e = positions[faces]
    area3 = 0.5 * np.linalg.norm(np.cross(e[:, 1] - e[:, 0], e[:, 2] - e[:, 0]), axis=-1)
    scale = float(np.max(high - low)) or 1.0
    flat = np.abs(det) <= 1e-14
    if flat.any():
        raise _fail(p, f"has {int(flat.sum())} faces with no area in uv (face {int(np.flatnonzero(flat)[0])})")
    inverse = np.stack([np.stack([m[:, 1, 1], -m[:, 0, 1]], -1), np.stack([-m[:, 1, 0], m[:, 0, 0]], -1)], 1)
    inverse = inverse / det[:, None, None]
    d1, d2 = e[:, 1] - e[:, 0], e[:, 2] - e[:, 0]
    pu = d1 * inverse[:, 0, 0, None] + d2 * inverse[:, 1, 0, None]
    pv = d1 * inverse[:, 0, 1, None] + d2 * inverse[:, 1, 1, None]
    # uv counter-clockwise seen from the side the vertex normals face: dP/du x dP/dv along N.
    n_face = normals[faces].sum(axis=1)
    turn = np.einsum("ij,ij->i", np.cross(pu, pv), n_face)
    solid = area3 > 1e-12 * scale * scale
    mirrored = solid & (turn <= 0.0)
    if mirrored.any():
        which = "all its faces" if mirrored.sum() == solid.sum() else f"{int(mirrored.sum())} faces"
        raise _fail(p, f"has UVs that turn clockwise seen from the normal side on {which} (a mirrored chart)")
    uv_area = 0.5 * np.abs(det)
    width = float(np.sum(uv_area * np.linalg.norm(pu, axis=-1)) / np.sum(uv_area))
    height = float(np.sum(uv_area * np.linalg.norm(pv, axis=-1)) / np.sum(uv_area))
    cells = _cells(uv, faces)
    wraps = seam_wraps(positions, uv, faces, scale)
    wraps_v = seam_wraps(positions, uv[:, ::-1], faces, scale)  # the same test with u and v swapped
    chart = MeshChart(positions, normals, uv, faces, inverse, pu, pv, (width, height), cells, wraps, wraps_v)
    _check_overlap(chart, p)
    return chart


def seam_wraps(positions: np.ndarray, uv: np.ndarray, faces: np.ndarray, scale: float) -> bool:
    """Whether u wraps: the vertices of faces at u = 0 and those at u = 1 are pairwise one point
    in 3D at the same v (a tube cut open along a seam, its seam vertices doubled), and both run
    the chart's whole v range. With uv's columns swapped: whether v wraps."""
    used = np.unique(faces)
    left = used[uv[used, 0] <= 1e-9]
    right = used[uv[used, 0] >= 1.0 - 1e-9]
    if len(left) < 2 or len(left) != len(right):
        return False
    left, right = left[np.argsort(uv[left, 1])], right[np.argsort(uv[right, 1])]
    span = uv[used, 1].min(), uv[used, 1].max()
    same_v = np.allclose(uv[left, 1], uv[right, 1], atol=1e-9)
    whole = np.isclose(uv[left, 1].min(), span[0], atol=1e-9) and np.isclose(uv[left, 1].max(), span[1], atol=1e-9)
    return bool(same_v and whole and np.abs(positions[left] - positions[right]).max() <= 1e-6 * scale)


def load_mesh(path: str | Path) -> MeshChart:
    """The checked chart of a mesh file (raises MeshError naming the file)."""
    p = Path(path)
    try:
        st = p.stat()
        stamp = (st.st_mtime_ns, st.st_size)
    except OSError:
        raise _fail(p, "not found") from None
    return _load(str(p), stamp)


def _cells(uv: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The locator grid: about one face per cell, each cell listing the faces whose uv box touches it."""
    side = max(1, int(math.ceil(math.sqrt(len(faces)))))
    t = uv[faces]
    lo = np.clip(np.floor(t.min(axis=1) * side).astype(np.int64), 0, side - 1)
    hi = np.clip(np.floor(t.max(axis=1) * side).astype(np.int64), 0, side - 1)
    return _fill_cells(lo, hi, side)


def _fill_cells(lo: np.ndarray, hi: np.ndarray, side: int) -> np.ndarray:
    """(side, side, K) int32: the faces whose cell box [lo, hi] (cu, cv) covers each cell, -1 padded."""
    span = hi - lo + 1
    counts = span[:, 0] * span[:, 1]
    face = np.repeat(np.arange(len(lo)), counts)
    k = np.arange(len(face)) - np.repeat(np.cumsum(counts) - counts, counts)  # the cell's index in its box
    cu = lo[face, 0] + k % span[face, 0]
    cv = lo[face, 1] + k // span[face, 0]
    cell = cv * side + cu
    order = np.argsort(cell, kind="stable")
    cell, face = cell[order], face[order]
    first = np.searchsorted(cell, cell, side="left")
    slot = np.arange(len(cell)) - first
    cells = np.full((side * side, max(1, int(slot.max()) + 1 if len(slot) else 1)), -1, dtype=np.int32)
    cells[cell, slot] = face
    return cells.reshape(side, side, -1)


def _locate(chart_uv, faces, inverse, cells, query):
    """`_locate_chunk` over queries in chunks (bounded memory: K candidates each)."""
    parts = [_locate_chunk(chart_uv, faces, inverse, cells, query[i:i + LOCATE_CHUNK])
             for i in range(0, max(len(query), 1), LOCATE_CHUNK)]
    return tuple(np.concatenate([p[k] for p in parts]) for k in range(4))


def _locate_chunk(chart_uv, faces, inverse, cells, query):
    """(face, (b1, b2), inside, holders) per query uv: the face holding it (or the candidate of its
    cell it is nearest to inside of, -1 with none), barycentrics b1, b2 (b0 = 1 - b1 - b2), whether
    it is inside, and how many faces hold it strictly (more than one: overlapping UVs)."""
    side = cells.shape[0]
    cu = np.clip(np.floor(query[:, 0] * side).astype(np.int64), 0, side - 1)
    cv = np.clip(np.floor(query[:, 1] * side).astype(np.int64), 0, side - 1)
    candidates = cells[cv, cu]  # (n, K)
    real = candidates >= 0
    f = np.where(real, candidates, 0)
    d = query[:, None, :] - chart_uv[faces[f, 0]]
    b = np.einsum("nkij,nkj->nki", inverse[f], d)
    low = np.minimum(1.0 - b[..., 0] - b[..., 1], np.minimum(b[..., 0], b[..., 1]))
    low = np.where(real, low, -np.inf)
    best = np.argmax(low, axis=1)
    rows = np.arange(len(query))
    face = np.where(real[rows, best], candidates[rows, best], -1).astype(np.int64)
    inside = low[rows, best] >= -INSIDE_EPS
    holders = np.sum(low > OVERLAP_EPS, axis=1)
    return face, b[rows, best], inside, holders


def _check_overlap(chart: MeshChart, path: Path) -> None:
    rows, cols = longer_side_shape(chart.size, OUTLINE_TEXELS)
    _, _, _, holders = _locate(chart.uv, chart.faces, chart.inverse, chart.cells, texel_centres(rows, cols))
    twice = np.flatnonzero(holders > 1)
    if len(twice):
        u, v = texel_centres(rows, cols)[twice[0]]
        raise _fail(path, f"has overlapping UVs: two faces cover the same uv (at u = {u:.3f}, v = {v:.3f})")


@dataclass(frozen=True)
class Lookup:
    """Where uv points lie on the mesh: face, barycentrics (b0, b1, b2), clamped into the face off the
    surface, and whether each point is on it."""

    face: np.ndarray
    bary: np.ndarray
    on: np.ndarray


def locate(chart: MeshChart, uv: Any) -> Lookup:
    """The face and barycentrics of each uv (n, 2). Off the surface: the nearest face of the point's
    cell (or, in an empty cell, the face with the nearest uv centroid), barycentrics clamped into it,
    so that every lookup is defined and continuous up to the edge."""
    q = np.ascontiguousarray(np.asarray(uv, dtype=np.float64).reshape(-1, 2))
    face, b12, on, _ = _locate(chart.uv, chart.faces, chart.inverse, chart.cells, q)
    lost = face < 0
    if lost.any():
        centroids = chart.uv[chart.faces].mean(axis=1)
        nearest = np.argmin(((q[lost, None, :] - centroids[None]) ** 2).sum(-1), axis=1)
        face[lost] = nearest
        d = q[lost] - chart.uv[chart.faces[nearest, 0]]
        b12[lost] = np.einsum("nij,nj->ni", chart.inverse[nearest], d)
    bary = np.concatenate([1.0 - b12.sum(axis=1, keepdims=True), b12], axis=1)
    off = ~on
    if off.any():
        clamped = np.clip(bary[off], 0.0, None)
        bary[off] = clamped / clamped.sum(axis=1, keepdims=True)
    return Lookup(face, bary, on)


# How far from orthonormal a face's chart derivatives may be for the chart to count as isometric.
ISOMETRIC_TOLERANCE = 1e-6


class Mesh(SurfaceKind):
    name = "mesh"
    KEYS = ("mesh",)
    PATH_KEYS = ("mesh",)
    TILT_MAX = DEFAULT_TILT  # not read: the file says how the mesh lies (another tilt is refused)
    curved = True

    @classmethod
    def chart_size(cls, keys: dict[str, Any]) -> tuple[float, float] | None:
        path = keys.get("mesh")
        if not isinstance(path, str):
            raise ValueError("mesh: is required for shape = \"mesh\" (a mesh file with UVs, relative to the shot)")
        if keys.get("tilt", DEFAULT_TILT) != DEFAULT_TILT:
            raise ValueError('tilt: not read by shape "mesh" (the mesh file says how it lies; leave it out)')
        return load_mesh(path).size

    @cached_property
    def chart(self) -> MeshChart:
        return load_mesh(self.section.mesh)

    @property
    def wraps_u(self) -> bool:  # type: ignore[override]
        return self.chart.wraps_u

    @property
    def wraps_v(self) -> bool:  # type: ignore[override]
        return self.chart.wraps_v

    @cached_property
    def developable(self) -> bool:  # type: ignore[override]
        """Whether the chart is isometric: every face's dP/dx and dP/dy orthonormal (to 1e-6), as a
        flat or developable sheet unrolled by arc length (the tests' tube). Chart metres are then
        true and moving straight in the chart transports the frame, so the kernels take the flat
        path; any other chart moves by the metric and the transport (model.md 1)."""
        w, h = self.size
        px, py = self.chart.pu / w, self.chart.pv / h
        off = np.abs(np.stack([np.einsum("ij,ij->i", px, px) - 1.0, np.einsum("ij,ij->i", py, py) - 1.0,
                               np.einsum("ij,ij->i", px, py)]))
        return bool(off.max() < ISOMETRIC_TOLERANCE)

    @cached_property
    def field_shape(self) -> tuple[int, int]:  # type: ignore[override]
        """TEXELS_PER_FACE texels along the median face's shortest edge (chart metres)."""
        c = self.chart
        corners = c.uv[c.faces] * np.asarray(self.size)
        edge = float(np.median(np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=-1).min(axis=1)))
        longer = max(self.size) * TEXELS_PER_FACE / max(edge, 1e-12)
        return longer_side_shape(self.size, int(np.clip(np.ceil(longer), FIELD_TEXELS_MIN, OUTLINE_TEXELS)))

    @property
    def outline_shape(self) -> tuple[int, int]:  # type: ignore[override]
        return longer_side_shape(self.size, OUTLINE_TEXELS)

    def _frame(self, uv: Any) -> tuple[Lookup, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(lookup, X, V, N, interpolated normal's length) at uv."""
        c = self.chart
        hit = locate(c, uv)
        n = np.einsum("nk,nkj->nj", hit.bary, c.normals[c.faces[hit.face]])
        length = np.linalg.norm(n, axis=-1, keepdims=True)
        normal = n / length
        # dP/du is constant over a face; made tangent to the smooth normal it turns with it, so the
        # frame is continuous across edges (on a fine cylinder: the exact tangent, not the chord).
        pu = c.pu[hit.face]
        x_axis = pu - np.sum(pu * normal, axis=-1, keepdims=True) * normal
        x_axis /= np.linalg.norm(x_axis, axis=-1, keepdims=True)
        return hit, x_axis, np.cross(normal, x_axis), normal, length

    def on_surface(self, uv: Any) -> np.ndarray:
        return locate(self.chart, uv).on

    def point(self, uv: Any) -> np.ndarray:
        c = self.chart
        hit = locate(c, uv)
        return np.einsum("nk,nkj->nj", hit.bary, c.positions[c.faces[hit.face]])

    def axes(self, uv: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        _, x_axis, v_axis, normal, _ = self._frame(uv)
        return x_axis, v_axis, normal

    def metric(self, uv: Any) -> np.ndarray:
        """(n, 3) (j_xx, j_xy, j_yy): dP = (j_xx dx + j_xy dy) X + j_yy dy V from chart metres to
        surface metres, dP/dx and dP/dy of the face taken in the tangent plane of the smooth normal
        (their part along N is the faceting)."""
        hit, x_axis, v_axis, _, _ = self._frame(uv)
        w, h = self.size
        pu, pv = self.chart.pu[hit.face] / w, self.chart.pv[hit.face] / h
        return np.stack([np.sum(pu * x_axis, -1), np.sum(pv * x_axis, -1), np.sum(pv * v_axis, -1)], axis=-1)

    def curvature(self, uv: Any) -> np.ndarray:
        """The second fundamental form of the interpolated normal N in the orthonormal frame (base.py):
        in chart metres k_ab = dN/dx_a . dP/dx_b, symmetrised (positive where the surface bends away
        from N), then J^-T K J^-1 with the metric J."""
        c = self.chart
        hit, _, _, normal, length = self._frame(uv)
        f = c.faces[hit.face]
        d1 = c.normals[f[:, 1]] - c.normals[f[:, 0]]
        d2 = c.normals[f[:, 2]] - c.normals[f[:, 0]]
        inv = c.inverse[hit.face]
        w, h = self.size
        dn = []
        for col, span in ((0, w), (1, h)):  # d(n / |n|) along x and y: the tangential part over |n|
            raw = d1 * inv[:, 0, col, None] + d2 * inv[:, 1, col, None]
            raw = raw - np.sum(raw * normal, -1, keepdims=True) * normal
            dn.append(raw / length / span)
        px, py = c.pu[hit.face] / w, c.pv[hit.face] / h
        kxx = np.sum(dn[0] * px, -1)
        kyy = np.sum(dn[1] * py, -1)
        kxy = 0.5 * (np.sum(dn[0] * py, -1) + np.sum(dn[1] * px, -1))
        j = self.metric(uv)
        a, b, d = j[:, 0], j[:, 1], j[:, 2]  # J = [[a, b], [0, d]]; J^-1 = [[1/a, -b/(a d)], [0, 1/d]]
        i00, i01, i11 = 1.0 / a, -b / (a * d), 1.0 / d
        oxx = kxx * i00 * i00
        oxy = i00 * (kxx * i01 + kxy * i11)
        oyy = kxx * i01 * i01 + 2.0 * kxy * i01 * i11 + kyy * i11 * i11
        return np.stack([oxx, oxy, oyy], axis=-1)

    def sky_area_factor(self, uv: Any, up: np.ndarray) -> np.ndarray:
        """The cosine to where the rain comes from (the simulation multiplies it by the true area per
        chart area, the metric's j_xx j_yy); 0 off the surface."""
        hit, _, _, normal, _ = self._frame(uv)
        return np.where(hit.on, np.maximum(normal @ up, 0.0), 0.0)

    # --- the default camera: along the mesh's mean normal, framing its bounding box ----------------
    def _view_frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(right, up, towards the camera): the area-weighted mean vertex normal, and world +z made
        orthogonal to it for up (world +y where the mesh faces straight up or down)."""
        c = self.chart
        e = c.positions[c.faces]
        weights = 0.5 * np.linalg.norm(np.cross(e[:, 1] - e[:, 0], e[:, 2] - e[:, 0]), axis=-1)
        toward = (c.normals[c.faces].mean(axis=1) * weights[:, None]).sum(axis=0)
        toward = toward / np.linalg.norm(toward) if np.linalg.norm(toward) > 0 else np.array([0.0, -1.0, 0.0])
        up = np.array([0.0, 0.0, 1.0])
        if abs(toward @ up) > 0.99:
            up = np.array([0.0, 1.0, 0.0])
        up = up - (up @ toward) * toward
        up /= np.linalg.norm(up)
        return np.cross(up, toward), up, toward

    def default_view_direction(self) -> np.ndarray:
        return -self._view_frame()[2]

    def default_up(self) -> np.ndarray:
        return self._view_frame()[1]

    def camera_distance(self, fov: float, resolution: tuple[int, int], framing: str) -> float:
        # The vertices' extent across the view, plus how far the nearest stands out toward the camera.
        right, up, toward = self._view_frame()
        p = self.chart.positions[self.chart.faces].reshape(-1, 3)  # the vertices faces use
        across = p @ right, p @ up
        extent = tuple(2.0 * float(np.max(np.abs(a))) for a in across)
        return fit_distance(extent, fov, resolution, framing) + float(np.max(p @ toward))

    def facing_frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self._view_frame()

    def triangles(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        c = self.chart
        return c.positions, c.normals, c.uv, c.faces.astype(np.uint32)

    def hidden_point(self) -> np.ndarray:
        # Behind the vertex nearest the view axis, along the view.
        _, _, toward = self._view_frame()
        p = self.chart.positions[self.chart.faces].reshape(-1, 3)
        off_axis = p - (p @ toward)[:, None] * toward
        nearest = p[np.argmin(np.linalg.norm(off_axis, axis=-1))]
        return nearest - PARK_DEPTH * toward


SURFACE = Mesh
