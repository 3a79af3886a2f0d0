"""The `droplets` command: parses arguments and calls the library, nothing more."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from . import __version__
from .config import InputError, load_shot


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _progress_bar(desc: str) -> Callable[[int, int], None]:
    """A (done, total) callback drawing a tqdm bar on stderr: frames, seconds per frame (always
    s/frame, however fast), elapsed and time left."""
    from tqdm import tqdm

    state: dict[str, Any] = {}

    def update(done: int, total: int) -> None:
        if "bar" not in state:
            state["bar"] = tqdm(
                total=total,
                desc=desc,
                unit="frame",
                file=sys.stderr,
                leave=True,
                bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} frames [{elapsed}<{remaining}{postfix}]",
            )
            state["start"] = time.perf_counter()
        bar = state["bar"]
        if done > bar.n:
            bar.set_postfix_str(f"{(time.perf_counter() - state['start']) / done:.2f} s/frame", refresh=False)
        bar.update(done - bar.n)
        if done >= total:
            bar.close()

    return update


# --- commands -------------------------------------------------------------------------------


def cmd_check(args: argparse.Namespace) -> int:
    shot = load_shot(args.shot)
    print(f"# {args.shot}: valid. The resolved shot, every default filled in:")
    print(shot.to_toml(), end="")
    return 0


def cmd_keys(args: argparse.Namespace) -> int:
    from .config import key_reference

    print(key_reference(), end="")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from .stages import shot_paths, simulate_shot

    shot = load_shot(args.shot)
    paths = shot_paths(shot, args.out)
    manifest = simulate_shot(shot, paths, args.frames, _progress_bar(f"simulate {shot.shot.name}"))
    rate = manifest["droplet_substeps"] / max(manifest["seconds"], 1e-9)
    print(
        f"{manifest['frames']} frames of {shot.shot.name} in {paths.sim} "
        f"({manifest['seconds']:.2f} s, {rate:.3g} droplet-substeps/s)"
    )
    return 0


def cmd_preview(args: argparse.Namespace) -> int:
    from .preview import write_preview
    from .stages import ensure_simulation, shot_paths

    shot = load_shot(args.shot)
    paths = shot_paths(shot, args.out)
    ensure_simulation(shot, paths, shot.shot.frames, _progress_bar(f"simulate {shot.shot.name}"))
    for written in write_preview(shot, paths):
        print(written)
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    if args.what == "sim":
        from .bench import bench_sim

        bench_sim()
    if args.what == "render":
        from .bench_render import bench_render

        bench_render()
    if args.what == "tests":
        from .refcases import bench_image_suite

        return bench_image_suite()
    return 0


# --- image-comparison references (issue 4) --------------------------------------------------


def cmd_refs(args: argparse.Namespace) -> int:
    from .refcases import CASES, REFERENCE_DIR, REFERENCE_SPP, reference_paths, write_reference

    folder = args.dir or REFERENCE_DIR
    spp = args.spp or REFERENCE_SPP
    unknown = [name for name in args.cases if name not in CASES]
    if unknown:
        raise InputError(f"refs: unknown case {unknown[0]!r} (cases: {', '.join(CASES)})")
    names = args.cases or list(CASES)
    if not args.update:
        for name in names:
            ref, var = reference_paths(name, folder)
            state = "ok" if ref.is_file() and var.is_file() else "MISSING"
            print(f"{name:16} {state:8} {CASES[name].what}")
        return 0
    for name in names:
        started = time.perf_counter()
        ref, var = write_reference(CASES[name], folder, spp)
        print(f"{name}: {ref.name}, {var.name} ({spp} spp, {time.perf_counter() - started:.1f} s)")
    return 0


# --- render stage commands (issue 3) --------------------------------------------------------


def cmd_render(args: argparse.Namespace) -> int:
    from .render import prepare_render, render_shot

    shot, frames, variant, sim, paths = prepare_render(
        args.shot, frames=args.frames, spp=args.spp, resolution=args.resolution, variant=args.variant,
        out=args.out, sim=args.sim, progress=_progress_bar(f"simulate {args.shot.stem}"),
    )
    result = render_shot(
        shot, paths, frames, variant, overwrite=args.overwrite, preview=args.preview,
        progress=_progress_bar(f"render {shot.shot.name}"), sim=sim,
    )
    per_frame = sum(result.seconds) / max(len(result.seconds), 1)
    print(
        f"{len(result.rendered)} frames of {shot.shot.name} rendered into {paths.frames} "
        f"({per_frame:.2f} s/frame, {variant}), {len(result.skipped)} already there"
    )
    if result.contact_sheet is not None:
        print(result.contact_sheet)
    return 0


def cmd_doctor(args: argparse.Namespace) -> int:
    from .variants import doctor_report

    for line in doctor_report():
        print(line)
    return 0


# --- parser ---------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="droplets",
        description="Water droplets running down structured surfaces: simulate, preview, render.",
    )
    parser.add_argument("--version", action="version", version=f"droplets {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("check", help="validate a shot file and print it resolved")
    p.add_argument("shot", type=Path, metavar="SHOT")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("keys", help="print every shot-file key with its default and meaning (Markdown)")
    p.set_defaults(func=cmd_keys)

    p = sub.add_parser("simulate", help="run the simulation stage: droplet states and trail maps")
    p.add_argument("shot", type=Path, metavar="SHOT")
    p.add_argument("--out", type=Path, help="output folder (default: outputs/<shot name>)")
    p.add_argument("--frames", type=_positive_int, metavar="N", help="frames to simulate (default: the shot's)")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("preview", help="trajectories and trail over the texture (PNG) and a trail animation (GIF)")
    p.add_argument("shot", type=Path, metavar="SHOT")
    p.add_argument("--out", type=Path, help="output folder (default: outputs/<shot name>)")
    p.set_defaults(func=cmd_preview)

    p = sub.add_parser("render", help="path-trace the simulated frames into EXR frames (Mitsuba 3)")
    p.add_argument("shot", type=Path, metavar="SHOT")
    p.add_argument("--frames", metavar="RANGE", help="frames to render: 1-48, 7 or 1,5,9-12 (default: all)")
    p.add_argument("--spp", type=_positive_int, metavar="N", help="samples per pixel (default: the shot's)")
    p.add_argument("--resolution", metavar="WxH", help="frame size in pixels, e.g. 640x360")
    p.add_argument("--variant", metavar="V", help="auto|cuda|llvm|scalar (default: the shot's, auto)")
    p.add_argument("--out", type=Path, help="output folder (default: outputs/<shot name>)")
    p.add_argument("--sim", type=Path, metavar="DIR", help="render the simulation in DIR (never simulate)")
    p.add_argument("--overwrite", action="store_true", help="render frames that already exist again")
    p.add_argument("--preview", action="store_true", help="also write sRGB PNG previews and a contact sheet")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("doctor", help="print the variants, LLVM, GPU, threads and versions found")
    p.set_defaults(func=cmd_doctor)

    p = sub.add_parser("refs", help="list the image-test references, or render them anew (--update)")
    p.add_argument("cases", nargs="*", metavar="CASE", help="cases (default: all)")
    p.add_argument("--update", action="store_true", help="render the references at high spp and store them")
    p.add_argument("--spp", type=_positive_int, help="reference samples per pixel (default 16384)")
    p.add_argument("--dir", type=Path, help="reference folder (default: tests/references)")
    p.set_defaults(func=cmd_refs)

    p = sub.add_parser("bench", help="print performance figures")
    p.add_argument(
        "what", choices=["sim", "render", "tests"],
        help="sim: droplet-substeps per second; render: per-frame overheads and droplet scaling; "
        "tests: wall time of the image-comparison suite",
    )
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"droplets: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("droplets: interrupted", file=sys.stderr)
        return 130
