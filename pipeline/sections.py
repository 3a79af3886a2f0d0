"""The building blocks of the shot configuration (`pipeline/config.py`) that the physics models'
own config classes (`pipeline/sim/models/*_config.py`) share: the strict frozen section and the
constrained number types. A leaf: imports nothing else of the pipeline (and no numba).
"""

from __future__ import annotations

from typing import Annotated, ClassVar

from pydantic import BaseModel, ConfigDict, Field


class _Section(BaseModel):
    # strict: no silent "48" -> 48 or true -> 1 coercion; frozen: stages cannot mutate the shot;
    # TOML's nan and inf are refused everywhere: no key has a use for them.
    model_config = ConfigDict(
        extra="forbid", frozen=True, strict=True, use_attribute_docstrings=True, allow_inf_nan=False
    )


UnitInterval = Annotated[float, Field(ge=0, le=1)]
# A drop's contact radius a, metres (10 um to 5 cm), and a [min, max] range of them.
ContactRadius = Annotated[float, Field(ge=1e-5, le=0.05)]
RadiusRange = tuple[ContactRadius, ContactRadius]
# World coordinates and directions: a scene within 10 km of the origin (float32 in the renderer
# keeps millimetres there).
Coordinate = Annotated[float, Field(ge=-1e4, le=1e4)]
Vec3 = tuple[Coordinate, Coordinate, Coordinate]
Angle = Annotated[float, Field(gt=0, lt=180)]
# The longest name a file system takes is 255 bytes; frames add ".FFFF.exr" and a temporary prefix.
NAME_MAX = 100


def _check_range(key: str, pair: tuple[float, float]) -> None:
    """A [min, max] key whose ends are reversed, named the way `_describe` reads it."""
    if pair[0] > pair[1]:
        raise ValueError(f"{key}: min {pair[0]} is larger than max {pair[1]}")


Gravity = tuple[
    Annotated[float, Field(ge=-1000, le=1000)],
    Annotated[float, Field(ge=-1000, le=1000)],
    Annotated[float, Field(ge=-1000, le=1000)],
]

MODEL_DOC = (
    "Dynamics model: `jonsson-hast` is the paper's (model.md 3); `physical` adds friction against the "
    "velocity, pinning and the switches below (model.md 4). Keys marked with a model's name are read by "
    "that model only: under the other one they are refused."
)


class PhysicsSection(_Section):
    """What every model's [physics] has; each model's config class adds its own keys and sets
    `model` to its name (the tag of the union `config.Physics`)."""

    model: str
    gravity: Gravity = (0.0, 0.0, -9.81)
    """Gravity in m/s^2, world coordinates, Z up (each component within +-1000)."""

    OWN_KEYS: ClassVar[tuple[str, ...]] = ()
    """Keys outside [physics] that only this model reads: "section" (all its keys) or "section.key"."""
