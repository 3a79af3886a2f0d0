"""The AOVs (render.aovs): depth Z, shading normals N and first-hit albedo, named by the one
table in `render.channels` (the `aov` integrator's order)."""

from __future__ import annotations

import numpy as np

from ...config import Shot
from .base import Channel, FrameContext, Output

DEPTH = (Channel("Z", np.float32),)
NORMAL = tuple(Channel(f"N.{a}", np.float16) for a in "XYZ")
ALBEDO = tuple(Channel(f"albedo.{c}", np.float16) for c in "RGB")
# Coverage below this counts as no hit (the depth of a pixel that barely touches a shape is noise).
MIN_COVERAGE = 1e-4


def z_channel(depth: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Mean ray distance of a pixel's hits, inf where nothing is hit. The film averages depth over
    all of a pixel's samples, misses counting 0: dividing by the coverage (alpha) gives the mean
    over the hits."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(alpha > MIN_COVERAGE, depth / alpha, np.inf).astype(np.float32)


class Aovs(Output):
    name = "aovs"

    def enabled(self, shot: Shot) -> bool:
        return shot.render.aovs

    def channels(self, shot: Shot) -> tuple[Channel, ...]:
        return DEPTH + NORMAL + ALBEDO

    def compute(self, ctx: FrameContext) -> dict[str, np.ndarray]:
        out = {DEPTH[0].name: z_channel(ctx.aov("depth")[..., 0].astype(np.float32), ctx.image[..., 3])}
        for table, name in ((NORMAL, "normal"), (ALBEDO, "albedo")):
            data = ctx.aov(name)
            out.update({c.name: data[..., i].astype(c.dtype) for i, c in enumerate(table)})
        return out
