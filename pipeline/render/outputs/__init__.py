"""The outputs of a frame, each a module registered by name here and nowhere else (README
"Outputs"). The render loop computes every enabled `Output` into one EXR per frame and runs the
requested `Finisher`s on the written frames; it never names one. A new output is a module with
an `Output` subclass and one line in OUTPUTS.
"""

from __future__ import annotations

from collections.abc import Iterable

from ...config import Shot
from .aovs import Aovs
from .base import Channel, Finisher, FrameContext, Output
from .beauty import Beauty
from .mask import Mask
from .previews import ContactSheet, Previews

__all__ = ["Channel", "Finisher", "FrameContext", "Output", "OUTPUTS", "FINISHERS", "enabled_outputs",
           "finishers", "frame_channels"]

# Per-frame outputs by name, computed in this order (their channels share one EXR).
OUTPUTS: dict[str, Output] = {o.name: o for o in (Beauty(), Aovs(), Mask())}
# After-the-frames outputs by name (`--preview` asks for previews and the contact sheet).
FINISHERS: dict[str, Finisher] = {f.name: f for f in (Previews(), ContactSheet())}
PREVIEW = ("previews", "contact_sheet")


def enabled_outputs(shot: Shot) -> list[Output]:
    return [o for o in OUTPUTS.values() if o.enabled(shot)]


def frame_channels(shot: Shot) -> list[Channel]:
    """Every EXR channel a frame of `shot` holds (each output's, in registry order)."""
    return [c for o in enabled_outputs(shot) for c in o.channels(shot)]


def finishers(names: Iterable[str]) -> list[Finisher]:
    """The named finishers with those they read first (unknown names: KeyError naming them)."""
    wanted = set(names)
    unknown = wanted - FINISHERS.keys()
    if unknown:
        raise KeyError(f"unknown finisher(s) {sorted(unknown)} (known: {sorted(FINISHERS)})")
    for name in list(wanted):
        wanted.update(FINISHERS[name].after)
    ordered: list[Finisher] = []
    while len(ordered) < len(wanted):
        for name in FINISHERS:
            f = FINISHERS[name]
            if name in wanted and f not in ordered and all(FINISHERS[a] in ordered for a in f.after):
                ordered.append(f)
    return ordered
