"""Which sample counts each Mitsuba sampler can render, and a frame's passes for it (model.md 7).

A frame renders in passes (`loop.sample_passes`), each one `mi.render` call whose spp must be a
power of two (so no drjit work block splits a pixel, loop.LLVM_BLOCK_LANES) AND a count the
sampler takes as it is: Mitsuba 3.9 rounds a count it cannot stratify up to one it can (checked
with `set_sample_count`), which would break both the power of two and the frame's spp.
- `independent`: any count; passes are powers of two.
- `stratified` (n x n jittered grid) and `multijitter` (correlated multi-jittered): square
  counts; the powers of two among them are the powers of four (1, 4, 16, 64, ...).
- `ldsampler` (scrambled (0,2)-sequence): powers of four from 4 up (1 and 2 round up to 4).
- `orthogonal` (orthogonal array-based Latin hypercube): squares of a prime; the only power of
  two among them is 4, so it renders in passes of 4.
A spp the passes cannot sum to exactly (a multiple of 4 for `ldsampler` and `orthogonal`) is
rounded up; the frame header's `spp` is what was rendered and `sppRequested` the shot's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import get_args

from ..config import SamplerName

SAMPLERS: tuple[str, ...] = get_args(SamplerName)


@dataclass(frozen=True)
class PassRule:
    """A sampler's valid pass sizes: powers of `base` from `smallest` up to `largest` (None: any)."""

    base: int
    smallest: int = 1
    largest: int | None = None


RULES: dict[str, PassRule] = {
    "independent": PassRule(base=2),
    "stratified": PassRule(base=4),
    "multijitter": PassRule(base=4),
    "ldsampler": PassRule(base=4, smallest=4),
    "orthogonal": PassRule(base=4, smallest=4, largest=4),
}


def rendered_spp(sampler: str, spp: int) -> int:
    """The spp a frame of `spp` requested renders with `sampler`: rounded up to a multiple of the
    sampler's smallest pass."""
    q = RULES[sampler].smallest
    return -(-spp // q) * q


def _largest_power(base: int, at_most: int) -> int:
    p = 1
    while p * base <= at_most:
        p *= base
    return p


def sampler_passes(sampler: str, pixels: int, spp: int, limit: int, max_pass_spp: int) -> list[int]:
    """Split `rendered_spp(sampler, spp)` into passes, largest first: each a valid count for the
    sampler, a power of two, at most `max_pass_spp` (itself a power of two), with pixels x pass <=
    `limit`. The same arguments always give the same passes (so the same seeds and image)."""
    if pixels < 1 or spp < 1:
        raise ValueError(f"sampler_passes: pixels ({pixels}) and spp ({spp}) must be positive")
    rule = RULES[sampler]
    room = min(limit // pixels, max_pass_spp, rule.largest or max_pass_spp)
    if room < rule.smallest:
        raise ValueError(
            f"sampler_passes: {pixels} pixels exceed {limit} samples per pass at the {sampler} sampler's "
            f"smallest pass ({rule.smallest} spp)"
        )
    cap = _largest_power(rule.base, room)
    total = rendered_spp(sampler, spp)
    passes = [cap] * (total // cap)
    rest = total % cap
    size = cap
    while rest:  # the remainder's digits in `base`, largest first (each a multiple of `smallest`)
        size //= rule.base
        passes += [size] * (rest // size)
        rest %= size
    return passes


def pass_count(sampler: str, spp: int) -> int:
    """The largest pass `sampler` takes as it is with at most `spp` samples (at least its smallest):
    the count to load a scene's sampler with, and the denoiser's guide pass (loop.GUIDE_SPP)."""
    rule = RULES[sampler]
    return max(rule.smallest, _largest_power(rule.base, min(spp, rule.largest or spp)))
