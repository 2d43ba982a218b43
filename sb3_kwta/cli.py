"""Command-line interface: ``python -m sb3_kwta <command>`` or ``sb3-kwta <command>``."""

from __future__ import annotations

import argparse
from collections.abc import Sequence


def _demo(args: argparse.Namespace) -> None:
    from sb3_kwta.demo import main as demo

    for path in demo(out_dir=args.out):
        print(f"saved {path}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sb3-kwta", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    demo = commands.add_parser("demo", help="run each task with a hand-written policy and save a picture of it")
    demo.add_argument("--out", default="runs/demo", help="folder for the pictures (default: runs/demo)")
    demo.set_defaults(func=_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    args.func(args)
