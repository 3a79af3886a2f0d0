"""The [physics] keys of `model = "jonsson-hast"` (the paper's model, `paper.py`; model.md 3).

No numba here: `pipeline.config` builds the [physics] union from this class, and `droplets check`
stays fast.
"""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import Field

from ...sections import PhysicsSection


class PaperPhysics(PhysicsSection):
    simulation: ClassVar[str] = "paper"
    """The module of this package that holds the model's `SIMULATION`."""

    model: Literal["jonsson-hast"] = "jonsson-hast"
    affinity: float = Field(3.0e-5, ge=0, le=1)
    """jonsson-hast: resistance alpha in newtons (eq. 1): droplets whose driving force |d| is below it stay put."""
    max_speed: float = Field(0.1, gt=0, le=100)
    """jonsson-hast: speed cap in m/s (paper 3.3)."""
    bump_epsilon: float = Field(0.02, ge=0, lt=1)
    """jonsson-hast: bumpiness threshold: a point is bumpy where N . N' < 1 - epsilon (eq. 9)."""
    bumpy_speed_factor: float = Field(0.4, gt=0, le=1)
    """jonsson-hast: on bumpy points the speed cap is max_speed times this factor."""


CONFIG = PaperPhysics
