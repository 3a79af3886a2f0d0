"""The tiny shot the end-to-end tests render (a 0.2 m brick square, a few drops, a coarse trail),
written once so every test that renders "a shot" renders the same one."""

from __future__ import annotations


def tiny_shot(
    frames: int = 6, *, fps: int | None = None, count: int = 6, trail_resolution: int = 96, aovs: bool = False
) -> str:
    """Shot-file text named "tiny"; tests vary it further by appending sections or replacing lines
    (`frames = N`, `aovs = true`, `texture = "brick"`), so keep those lines as they are."""
    return (
        '[shot]\nname = "tiny"\n'
        f"frames = {frames}\n"
        + (f"fps = {fps}\n" if fps is not None else "")
        + "seed = 2\n"
        '[surface]\ntexture = "brick"\nsize = [0.2, 0.2]\n'
        f"[droplets]\ncount = {count}\nradius = [0.004, 0.008]\n"
        f"[trail]\nresolution = {trail_resolution}\n"
        + ("[render]\naovs = true\n" if aovs else "")
    )
