"""What every kind of surface gives both stages (model.md 1): its chart and the default camera.

A surface is a chart: surface coordinates (u, v) in [0, 1]^2, which the simulation and every map
(texture, normals, trail) use, and the map from them to the world. A kind gives, at any uv, the
world point, the unit tangent frame (X along +u, V along +v) and the outward normal N = X x V,
the curvature of the shape in chart metres, whether u wraps round, where the chart's metres come
from (`size`), how the default camera sees it and the triangles the render draws (None for the
plane: Mitsuba's rectangle). Pure numpy: the simulation and the render both import it.

Chart metres: x = u W and y = v H, W x H = `size`. On the plane and on a cylinder (a developable
surface) these are true distances on the surface, so the kernels' metres need no metric.

The metric (model.md 1), for a kind that is not developable (a sphere, a mesh): at each uv the
local orthonormal frame is X^ = unit dP/dx (what `axes` returns as X), V^ = N x X^ (as V), and
`metric(uv)` gives (j_xx, j_xy, j_yy), the upper-triangular Jacobian from chart metres to true
surface metres in that frame:

    dP = (j_xx dx + j_xy dy) X^ + j_yy dy V^

j_xx = |dP/dx| > 0 and j_yy > 0 (the chart keeps its orientation). The identity on a developable
kind. The kernels keep velocities in m/s in (X^, V^) and move a drop by J^-1 (v dt) in the chart;
`connection(uv)` is how fast that frame turns per chart metre, (V^ . dX^/dx, V^ . dX^/dy), which
carries a drop's velocity into the frame at its new point (parallel transport: a free drop follows
a geodesic). Curvature is given in the same orthonormal frame, true metres^-1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

# The default camera frames the surface with this margin (config.py checks it can stand there).
FRAME_MARGIN = 1.06


@dataclass(frozen=True)
class View:
    """Where the default camera stands and looks: origin, target and image up, world."""

    origin: np.ndarray
    target: np.ndarray
    up: np.ndarray


def fit_distance(extent: tuple[float, float], fov_degrees: float, resolution: tuple[int, int], framing: str) -> float:
    """Metres from a W x H extent (facing the camera) to a camera with this horizontal fov that
    shows all of it (`fit`) or lets the tighter side fill the frame (`fill`)."""
    tan_x = math.tan(math.radians(fov_degrees) / 2)
    tan_y = tan_x * resolution[1] / resolution[0]
    w, h = extent
    if framing == "fill":
        return min(w / 2 / tan_x, h / 2 / tan_y) / FRAME_MARGIN
    return FRAME_MARGIN * max(w / 2 / tan_x, h / 2 / tan_y)


class SurfaceKind:
    """One kind of surface, bound to a shot's [surface] section."""

    name: ClassVar[str]
    KEYS: ClassVar[tuple[str, ...]] = ()
    """[surface] keys only this kind reads (refused under another kind, naming the kinds that read them)."""
    TILT_MAX: ClassVar[float] = 180.0
    """The largest `tilt`, degrees."""
    wraps_u: ClassVar[bool] = False
    """u = 0 and u = 1 are one line on the surface (a cylinder's seam)."""
    wraps_v: ClassVar[bool] = False
    """v = 0 and v = 1 are one line on the surface (a mesh tube whose seam runs along u)."""
    developable: ClassVar[bool] = True
    """Chart metres are true distances (the metric is the identity): the kernels keep their flat path."""
    poles: ClassVar[bool] = False
    """v = 0 and v = 1 are single points (a sphere's poles): a drop crossing one comes out at u + 1/2
    heading the other way in the chart."""
    UNREAD: ClassVar[tuple[str, ...]] = ()
    """Common [surface] keys this kind has no use for (refused when given, left out of the resolved shot)."""
    curved: ClassVar[bool] = False
    field_shape: ClassVar[tuple[int, int]] = (1, 1)
    """(rows, cols) of the chart field (local gravity, wind, curvature) a curved kind's kernels sample."""
    outline_shape: ClassVar[tuple[int, int]] = (1, 1)
    """(rows, cols) of the map of where the chart is surface (`simulation.chart_outline`): (1, 1) on
    a kind whose whole chart is."""
    DEFAULTS: ClassVar[dict[str, Any]] = {}
    """The kind's own keys' defaults, filled into the resolved shot."""
    PATH_KEYS: ClassVar[tuple[str, ...]] = ()
    """The kind's keys that name a file, relative to the shot file (made absolute before validation:
    the chart's size may come from the file)."""

    def __init__(self, section: Any):
        self.section = section

    @classmethod
    def chart_size(cls, section_keys: dict[str, Any]) -> tuple[float, float] | None:
        """[W, H] chart metres from the kind's own keys (raw TOML values), None where `size` is the
        kind's key (the plane)."""
        return None

    # --- the chart ---------------------------------------------------------------------------
    @property
    def size(self) -> tuple[float, float]:
        return tuple(self.section.size)

    def point(self, uv: Any) -> np.ndarray:
        """World positions (n, 3), metres, of surface coordinates uv (n, 2)."""
        raise NotImplementedError

    def axes(self, uv: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(X, V, N), each (n, 3) at uv (n, 2): the unit +u direction, V = N x X (the unit +v direction
        where the chart is orthogonal, as on every kind so far) and the outward normal: the
        orthonormal frame the kernels and the metric use."""
        raise NotImplementedError

    def metric(self, uv: Any) -> np.ndarray:
        """(n, 3) (j_xx, j_xy, j_yy) at uv: chart metres to true metres in the orthonormal frame
        (module header); the identity on a developable kind."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        j = np.zeros((len(uv), 3))
        j[:, 0] = j[:, 2] = 1.0
        return j

    def connection(self, uv: Any) -> np.ndarray:
        """(n, 2) radians per chart metre the frame (X^, V^) turns about N moving along +x and +y:
        (V^ . dX^/dx, V^ . dX^/dy), by central differences of `axes` (a kind may give it exactly)."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        _, v_axis, _ = self.axes(uv)
        out = np.zeros((len(uv), 2))
        h = 1e-5
        for k, length in enumerate(self.size):
            lo, hi = uv.copy(), uv.copy()
            lo[:, k] = np.clip(uv[:, k] - h, 0.0, 1.0)
            hi[:, k] = np.clip(uv[:, k] + h, 0.0, 1.0)
            dx = (self.axes(hi)[0] - self.axes(lo)[0]) / ((hi[:, k] - lo[:, k]) * length)[:, None]
            out[:, k] = np.sum(v_axis * dx, axis=-1)
        return out

    def on_surface(self, uv: Any) -> np.ndarray:
        """(n,) bool: whether uv (n, 2) lies on the surface (a mesh's chart has uv outside every
        face: a drop there has run off its edge). A kind that overrides it sets `outline_shape`."""
        return np.ones(len(np.asarray(uv, dtype=np.float64).reshape(-1, 2)), dtype=bool)

    def curvature(self, uv: Any) -> np.ndarray:
        """(n, 3) second fundamental form (k_xx, k_xy, k_yy) in the orthonormal frame (X^, V^), true
        metres^-1, at uv: the normal curvature along a unit direction e X^ + f V^ is
        k_xx e^2 + 2 k_xy e f + k_yy f^2, positive where the surface bends away from its normal
        (convex: a drop must be held on). On a developable kind the frame is the chart's."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        return np.zeros((len(uv), 3))

    def sky_area_factor(self, uv: Any, up: np.ndarray) -> np.ndarray | None:
        """(n,) the share of rain a surface element at uv catches per unit of its true area (its cosine
        to `up`, the unit direction the rain comes from: the sky parked, ahead and above in a moving
        car, model.md 4.9), None where rain is counted per unit of surface area as it is (the plane).
        The simulation multiplies it by the metric's j_xx j_yy (true area per chart area)."""
        if not self.curved:
            return None
        return np.maximum(self.axes(uv)[2] @ up, 0.0)

    # --- the render ---------------------------------------------------------------------------
    def default_view(self, fov: float, resolution: tuple[int, int], framing: str, target: np.ndarray,
                     up: np.ndarray | None) -> View:
        """Looking along `default_view_direction` at `target`, from the distance that frames the
        surface."""
        up = self.default_up() if up is None else up
        distance = self.camera_distance(fov, resolution, framing)
        return View(target - distance * self.default_view_direction(), target, up)

    def default_view_direction(self) -> np.ndarray:
        """Unit direction the default camera looks along."""
        raise NotImplementedError

    def default_up(self) -> np.ndarray:
        """The default camera's image up."""
        raise NotImplementedError

    def camera_distance(self, fov: float, resolution: tuple[int, int], framing: str) -> float:
        """Metres from the target to the default camera."""
        raise NotImplementedError

    def facing_frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(right, up, towards the default camera) of the surface as a whole, world: how a backplate
        behind it is laid out (a plane: its own X, V, N)."""
        return tuple(a[0] for a in self.axes(np.full((1, 2), 0.5)))

    def triangles(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """(positions (V, 3), normals (V, 3), uv (V, 2), faces (F, 3)) the render draws, None for a
        kind Mitsuba has a shape for (the plane's rectangle)."""
        return None

    def grid_triangles(self, cols: int, rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """`triangles` of a cols x rows grid of vertices evenly spaced in uv (u = 0 and u = 1 both
        present: a wrapping kind's seam vertices are doubled, so uv never jumps within a triangle),
        with the exact normals; counter-clockwise seen from the normal side ((+u, +v) is (X, V) and
        X x V = N)."""
        u, v = np.meshgrid(np.linspace(0.0, 1.0, cols), np.linspace(0.0, 1.0, rows))
        uv = np.stack([u.ravel(), v.ravel()], axis=-1)
        r, c = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
        a = (r * cols + c).ravel()
        b, d, e = a + 1, a + cols, a + cols + 1
        faces = np.concatenate([np.stack([a, b, e], -1), np.stack([a, e, d], -1)])
        return self.point(uv), self.axes(uv)[2], uv, faces.astype(np.uint32)

    def hidden_point(self) -> np.ndarray:
        """A world point the camera never sees (where the render parks unused drops)."""
        raise NotImplementedError
