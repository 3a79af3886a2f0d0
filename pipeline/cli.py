"""The `droplets` command: parses arguments and calls the library, nothing more."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__
from .config import InputError, load_shot


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _progress_bar(desc: str):
    """A progress callback (done, total) drawing a tqdm bar on stderr."""
    from tqdm import tqdm

    bar: dict[str, tqdm] = {}

    def update(done: int, total: int) -> None:
        if "bar" not in bar:
            bar["bar"] = tqdm(total=total, desc=desc, unit="frame", file=sys.stderr, leave=True)
        bar["bar"].update(done - bar["bar"].n)
        if done >= total:
            bar["bar"].close()

    return update


# --- commands -------------------------------------------------------------------------------


def cmd_check(args: argparse.Namespace) -> int:
    shot = load_shot(args.shot)
    print(f"# {args.shot}: valid. The resolved shot, every default filled in:")
    print(shot.to_toml(), end="")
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

    p = sub.add_parser("simulate", help="run the simulation stage: droplet states and trail maps")
    p.add_argument("shot", type=Path, metavar="SHOT")
    p.add_argument("--out", type=Path, help="output folder (default: outputs/<shot name>)")
    p.add_argument("--frames", type=_positive_int, metavar="N", help="frames to simulate (default: the shot's)")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("preview", help="trajectories and trail over the texture (PNG) and a trail animation (GIF)")
    p.add_argument("shot", type=Path, metavar="SHOT")
    p.add_argument("--out", type=Path, help="output folder (default: outputs/<shot name>)")
    p.set_defaults(func=cmd_preview)

    p = sub.add_parser("bench", help="print performance figures")
    p.add_argument("what", choices=["sim"], help="sim: droplet-substeps per second")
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
