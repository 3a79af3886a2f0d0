"""`droplets bench sim`: simulation throughput in droplet-substeps per second, trail on.

Each size runs the shipped fast path (numba, capsule stamping) and, in the same run, the plain
vectorised numpy step with point stamping, so the printed ratio is measured, not remembered.
Figures, never assertions: these machines are noisy.
"""

from __future__ import annotations

import math
import resource
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..config import Shot, parse_shot
from ..sim.models.paper import Simulation, reference_substep
from ..sim.models.physical import PhysicalSimulation
from ..sim.surface import build_surface

BENCH_COUNTS = (100, 10_000, 100_000)
COVERAGE = 0.1


def stamp_points(wetness: np.ndarray, x: np.ndarray, y: np.ndarray, width: float, height: float) -> None:
    """Point stamping: mark the one texel under each position fully wet (the bench's baseline)."""
    rows, cols = wetness.shape
    c = np.clip((x / width * cols).astype(np.int64), 0, cols - 1)
    r = np.clip(((height - y) / height * rows).astype(np.int64), 0, rows - 1)
    wetness[r, c] = 1.0


def baseline_frame(sim: Simulation) -> int:
    """One frame by the plain numpy path with point stamping (the benchmark's baseline)."""
    s, dyn = sim.state, sim.dynamics
    work = 0
    w, h = sim.shot.surface.size
    for _ in range(sim.shot.shot.substeps):
        work += int(s.alive.sum())
        reference_substep(s, dyn, sim._normals)
        stamp_points(sim.wetness, s.x[s.alive], s.y[s.alive], w, h)
    sim.state = s.select(s.alive)
    sim.frame += 1
    return work


def bench_shot(count: int) -> Shot:
    """A tall brick wall where every droplet keeps moving for the whole measurement."""
    return Shot().with_overrides("droplets", count=count, region=((0.0, 1.0), (0.6, 1.0))).with_overrides(
        "surface", size=(1.0, 2.0)
    ).with_overrides("physics", affinity=0.0)


def write_wall_mesh(path: Path, width: float = 1.0, height: float = 2.0, cells: tuple[int, int] = (32, 64),
                    shear: float = 0.0) -> Path:
    """An OBJ of the bench's wall as triangles (facing -y like the plane at tilt 90, u along x, v up);
    `shear` > 0 slants its UVs (u = (x + shear v) / (1 + shear)), so the chart is not isometric and
    the kernels move by the metric (model.md 1)."""
    u, v = np.meshgrid(np.linspace(0.0, 1.0, cells[0] + 1), np.linspace(0.0, 1.0, cells[1] + 1))
    lines = [f"v {(a - 0.5) * width:.9f} 0 {(b - 0.5) * height:.9f}" for a, b in zip(u.ravel(), v.ravel())]
    lines += [f"vt {(a + shear * b) / (1.0 + shear):.9f} {b:.9f}" for a, b in zip(u.ravel(), v.ravel())]
    lines += ["vn 0 -1 0"]
    cols = cells[0] + 1
    for r in range(cells[1]):
        for c in range(cells[0]):
            a, b, d, e = r * cols + c + 1, r * cols + c + 2, (r + 1) * cols + c + 1, (r + 1) * cols + c + 2
            lines += [f"f {a}/{a}/1 {b}/{b}/1 {e}/{e}/1", f"f {a}/{a}/1 {e}/{e}/1 {d}/{d}/1"]
    path.write_text("\n".join(lines) + "\n")
    return path


def mesh_shot(shot: Shot, mesh: Path) -> Shot:
    """The same shot on the wall as a triangle mesh (`shape = "mesh"`)."""
    data = shot.to_toml_dict()
    data["surface"] = {k: v for k, v in data["surface"].items() if k != "size"} | {"shape": "mesh", "mesh": str(mesh)}
    return parse_shot(data, "bench")


def bench_mesh(counts: tuple[int, ...], budget_s: float) -> list[dict]:
    """The paper's model on the wall as a plane and as a mesh of 4096 triangles, same drops and
    substeps: UVs by arc length (an isometric chart: the flat path) and slanted (the metric path).

    The three cases are measured interleaved (`measure`). `bench_mesh((10_000, 100_000), 3.0)`, three
    runs (2026-12-21, load 1.0-1.4): mesh/plane 1.24-1.27x, slanted/plane 1.41-1.48x at 1e4 and 1e5
    drops; the target is at most 1.5x. The slanted mesh's metric move reads five more channels a
    lookup and stamps its trail at true width (docs/benchmarks.md)."""
    rows = []
    print(f"{'droplets':>9} {'plane (substeps/s)':>19} {'mesh':>12} {'mesh/plane cost':>16} "
          f"{'slanted uv':>11} {'slanted/plane':>14}")
    with tempfile.TemporaryDirectory() as folder:
        mesh = write_wall_mesh(Path(folder) / "wall.obj")
        slanted = write_wall_mesh(Path(folder) / "slanted.obj", shear=0.1)
        for count in counts:
            shot = bench_shot(count)
            shots = [shot, mesh_shot(shot, mesh), mesh_shot(shot, slanted)]
            plane, *rates = measure([(Simulation(s, build_surface(s.surface)), lambda s: s.step_frame())
                                     for s in shots], budget_s)
            rows.append({"droplets": count, "plane": plane, "mesh": rates[0], "cost": plane / rates[0],
                         "slanted": rates[1], "slanted_cost": plane / rates[1]})
            print(f"{count:>9} {plane:>19.3g} {rates[0]:>12.3g} {plane / rates[0]:>15.2f}x "
                  f"{rates[1]:>11.3g} {plane / rates[1]:>13.2f}x")
    print("mesh: the chart field (local gravity, curvature) and the outline read per drop and substep;")
    print("slanted uv: also the metric and the frame's turn, read in the same lookup (the step by the trapezoid")
    print("rule between its start and the end it predicts, model.md 1), and the trail at its true width")
    return rows


def measure(cases: list[tuple[Simulation, Callable[[Simulation], int]]], budget_s: float) -> list[float]:
    """Droplet-substeps per second of each (sim, step) case, frame after frame for about `budget_s`
    each: one frame of every case in turn, so all meet the same load from elsewhere on the machine
    and their ratios hold; each case's rate is the median of its per-frame rates, so a burst of
    load does not skew it."""
    for sim, step in cases:
        step(sim)  # warm-up: JIT compilation and first-touch allocations are not throughput
    rates: list[list[float]] = [[] for _ in cases]
    start = time.perf_counter()
    while time.perf_counter() - start < budget_s * len(cases) and all(sim.frame < 200 for sim, _ in cases):
        for (sim, step), case_rates in zip(cases, rates):
            t0 = time.perf_counter()
            work = step(sim)
            case_rates.append(work / (time.perf_counter() - t0))
    return [float(np.median(r)) for r in rates]


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench_sim(counts: tuple[int, ...] = BENCH_COUNTS, budget_s: float = 2.0) -> list[dict]:
    surface = build_surface(bench_shot(1).surface)
    rows = []
    print("droplets bench sim: brick wall 1 x 2 m, 10 substeps/frame, trail 1024 texels, all droplets moving")
    print(f"{'droplets':>9} {'fast (substeps/s)':>18} {'baseline numpy+point':>21} {'ratio':>6} {'peak RSS':>9}")
    for count in counts:
        shot = bench_shot(count)
        fast, base = measure([(Simulation(shot, surface), lambda s: s.step_frame()),
                              (Simulation(shot, surface), baseline_frame)], budget_s)
        row = {"droplets": count, "fast": fast, "baseline": base, "ratio": fast / base, "rss": peak_rss_mib()}
        rows.append(row)
        print(f"{count:>9} {fast:>18.3g} {base:>21.3g} {fast / base:>5.1f}x {row['rss']:>6.0f} MiB")
    print("fast: numba, capsules stamped anti-aliased; baseline: vectorised numpy step, one texel per droplet")
    print()
    print(f"model = physical (friction, film, trail attraction; pinning off so all move), drops covering "
          f"{COVERAGE:.0%} of their region, with and without merging")
    print(f"{'droplets':>9} {'no merging (substeps/s)':>24} {'merging':>12} {'merging/none':>13}")
    for count in counts:
        # Constant coverage: 1 mm drops whose contact discs cover a tenth of their start region
        # (the top 40 % of a W x 2W wall sized to the count), so the merging work per drop is the
        # same at every count.
        width = math.sqrt(count * math.pi * 0.001**2 / (COVERAGE * 0.4 * 2.0))
        shot = bench_shot(count).with_overrides("surface", size=(width, 2.0 * width)).with_overrides(
            "physics", model="physical", material="glass", pearls=False, wetting=True, pinning=False
        ).with_overrides("droplets", radius=(0.0007, 0.0013))
        plain = shot.with_overrides("physics", merging=False)
        none, merged = measure([(PhysicalSimulation(plain, surface), lambda s: s.step_frame()),
                                (PhysicalSimulation(shot, surface), lambda s: s.step_frame())], budget_s)
        rows.append({"droplets": count, "physical": none, "merging": merged})
        print(f"{count:>9} {none:>24.3g} {merged:>12.3g} {none / merged:>12.2f}x slower")
    print("merging: a spatial hash after every substep (pipeline/sim/merging.py)")
    print()
    print("model = jonsson-hast on the same wall as a plane and as a triangle mesh (shape = \"mesh\")")
    rows += bench_mesh(counts, budget_s)
    return rows


# `droplets bench sim --quick`: a toy size (it runs end to end; its figures mean nothing).
QUICK = {"counts": (100,), "budget_s": 0.05}
