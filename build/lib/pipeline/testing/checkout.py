"""Finding the project checkout: the image references and shipped shots live there, not in the
installed package, so `droplets refs`, the image tests and the benchmarks look for it."""

from __future__ import annotations

from pathlib import Path

from ..config import InputError


def checkout_root() -> Path:
    """The checkout holding `tests/references` and `scenes/`: the working directory or a folder
    above it, else the source tree of an editable install."""
    here = Path.cwd().resolve()
    for folder in (here, *here.parents, Path(__file__).resolve().parents[2]):
        if (folder / "tests" / "references").is_dir() and (folder / "scenes").is_dir():
            return folder
    raise InputError(
        f"no project checkout (tests/references and scenes/) at or above {here}: "
        "run this from a checkout of the droplets repository"
    )


def reference_dir() -> Path:
    return checkout_root() / "tests" / "references"


def scenes_dir() -> Path:
    return checkout_root() / "scenes"
