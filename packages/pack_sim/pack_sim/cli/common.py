"""Shared command-line plumbing: scene and camera options, and errors reported without tracebacks."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable

from pack_msgs_py.box import PositionOutsideBoxError
from pack_sim.assets.catalogue import UnknownItemError
from pack_sim.assets.ycb import YCBFormatError
from pack_sim.camera import CameraConfig

USER_ERRORS = (UnknownItemError, PositionOutsideBoxError, YCBFormatError, ValueError, FileNotFoundError)


def add_scene_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("scene")
    g.add_argument(
        "--seed", type=int, default=0, help="scene seed (items are sampled from it unless --items)"
    )
    g.add_argument(
        "--items",
        type=str,
        default=None,
        help="comma-separated scene items, e.g. sugar_box,apple (default: 1-5 sampled from the seed)",
    )
    g.add_argument(
        "--mode",
        choices=["semantic", "random", "order"],
        default="semantic",
        help="semantic: thesis 2.2 rules; random: uniformly random drops (baseline data); order: the "
        "rules, items packed in the order given",
    )
    g.add_argument(
        "--ycb-root",
        type=str,
        default=None,
        help="folder with real YCB models (NNN_name/google_16k/textured.obj); default: generated meshes",
    )
    g.add_argument(
        "--catalogue",
        type=str,
        default=None,
        help="YAML file of your own items from meshes, with their labels (see docs/packing_world.md)",
    )
    c = parser.add_argument_group("camera")
    d = CameraConfig()
    c.add_argument("--width", type=int, default=d.width)
    c.add_argument("--height", type=int, default=d.height)
    c.add_argument("--fx", type=float, default=d.fx)
    c.add_argument("--fy", type=float, default=d.fy)
    c.add_argument(
        "--camera-height",
        type=float,
        default=d.height_above_floor,
        help="camera height above the box floor (m)",
    )
    c.add_argument("--points", type=int, default=10000, help="scene cloud size n")


def camera_config(args: argparse.Namespace) -> CameraConfig:
    return CameraConfig(
        width=args.width, height=args.height, fx=args.fx, fy=args.fy, height_above_floor=args.camera_height
    )


def parse_items(text: str | None) -> list[str] | None:
    if text is None:
        return None
    items = [t.strip() for t in text.split(",") if t.strip()]
    return items


def run_cli(main: Callable[[], dict]) -> int:
    """Run main(), print its result as JSON; user errors print one line to stderr and exit 2."""
    try:
        result = main()
    except USER_ERRORS as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2))
    return 0
