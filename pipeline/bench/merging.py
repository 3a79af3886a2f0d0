"""Merging cost against droplet count (model.md 4.8 asks for near-linear): seconds per call of
`merge_overlapping` for sparse drops that never touch (the common frame) and for dense ones that
merge in chains, and the cost per droplet relative to the smallest count. Figures, never
assertions: these machines are noisy. Run: python -m pipeline.bench.merging
"""

from __future__ import annotations

import time

import numpy as np

from ..geometry import WATER_DENSITY, droplet_mass
from ..sim.merging import merge_overlapping

ANGLE = 40.0
A_RANGE = (0.5e-3, 2e-3)  # contact radii, metres


def sparse_drops(count: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """Jittered lattice, spacing above twice the largest radius: no pair touches."""
    side = int(np.ceil(np.sqrt(count)))
    pitch = 2.0 * A_RANGE[1] * 1.5
    k = rng.permutation(side * side)[:count]  # lattice sites in random index order
    jitter = (pitch - 2.0 * A_RANGE[1]) / 2.0
    x = (k % side) * pitch + rng.uniform(-jitter, jitter, count)
    y = (k // side) * pitch + rng.uniform(-jitter, jitter, count)
    return x, y, rng.uniform(*A_RANGE, count)


def dense_drops(count: int, rng: np.random.Generator, fill: float = 0.5) -> tuple[np.ndarray, ...]:
    """Uniform in a square the discs would cover `fill` of: a large share merges, some in chains."""
    radius = rng.uniform(*A_RANGE, count)
    side = np.sqrt(np.pi * np.sum(radius**2) / fill)
    return rng.uniform(0.0, side, count), rng.uniform(0.0, side, count), radius


def arrays(x: np.ndarray, y: np.ndarray, radius: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
    n = x.shape[0]
    return [
        np.arange(n, dtype=np.int64),
        x,
        y,
        rng.normal(0.0, 0.05, n),
        rng.normal(-0.2, 0.05, n),
        np.asarray(droplet_mass(radius, ANGLE), np.float64),
        radius,
        np.ones(n, np.bool_),
        np.full(n, -1, np.int64),
    ]


def time_call(template: list[np.ndarray], repeats: int) -> tuple[float, int]:
    """Median seconds of one call on a fresh copy (copying is not timed), and its merge count."""
    times = []
    merges = 0
    for _ in range(repeats):
        work = [a.copy() for a in template]
        t0 = time.perf_counter()
        merges = merge_overlapping(*work, ANGLE, WATER_DENSITY)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), merges


def bench_merging(counts: tuple[int, ...] = (1000, 10_000, 100_000), repeats: int = 7) -> list[dict]:
    rng = np.random.default_rng(0)
    warm = arrays(*dense_drops(100, rng), rng)
    merge_overlapping(*warm, ANGLE, WATER_DENSITY)  # JIT compilation (or cache load) is not cost
    rows = []
    print("droplets bench merging: merge_overlapping, median of", repeats, "calls, single thread")
    print(f"{'droplets':>9} {'case':>7} {'merges':>7} {'s/call':>10} {'us/drop':>8} {'per-drop vs first':>18}")
    first: dict[str, float] = {}
    for count in counts:
        for case, make in (("sparse", sparse_drops), ("dense", dense_drops)):
            template = arrays(*make(count, rng), rng)
            seconds, merges = time_call(template, repeats)
            per_drop = seconds / count
            first.setdefault(case, per_drop)
            ratio = per_drop / first[case]
            rows.append({"droplets": count, "case": case, "merges": merges, "seconds": seconds, "ratio": ratio})
            print(f"{count:>9} {case:>7} {merges:>7} {seconds:>10.3g} {per_drop * 1e6:>8.3f} {ratio:>17.2f}x")
    print("sparse: jittered lattice, no pair touches; dense: uniform, discs would cover half the area")
    return rows


if __name__ == "__main__":
    bench_merging()
