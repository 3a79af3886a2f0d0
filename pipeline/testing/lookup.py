"""Texture lookups for tests: what a loaded Mitsuba texture returns at given uv (model.md 2's uv,
Mitsuba's texture space), in any variant."""

from __future__ import annotations

from typing import Any

import numpy as np


def texture_values(texture: Any, uv: np.ndarray, channels: int = 3) -> np.ndarray:
    """(n, channels) float64: `texture` (a dict to load or a loaded mi.Texture) evaluated at uv
    (n, 2); channels 1 uses eval_1, 3 eval."""
    import drjit as dr
    import mitsuba as mi

    tex = mi.load_dict(texture) if isinstance(texture, dict) else texture
    uv = np.asarray(uv, np.float64).reshape(-1, 2)

    def look(u: Any, v: Any) -> Any:
        si = dr.zeros(mi.SurfaceInteraction3f)
        si.uv = mi.Point2f(u, v)
        return tex.eval_1(si) if channels == 1 else tex.eval(si)

    if dr.is_jit_v(mi.Float):
        out = np.array(look(mi.Float(uv[:, 0]), mi.Float(uv[:, 1])), np.float64)
        return out.reshape(channels, -1).T
    return np.array([np.ravel(np.array(look(float(u), float(v)), np.float64)) for u, v in uv])
