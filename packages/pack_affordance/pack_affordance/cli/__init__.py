"""Command-line tools of pack_affordance (train, validate, predict) and the options they share."""

from __future__ import annotations

import argparse

from pack_affordance.inference.box_fit import BOX_TURNS


def add_box_turns_option(parser: argparse.ArgumentParser, whose: str = "the model's") -> None:
    """--box-turns: inference's average over the box's turns (AffordancePredictor box_turns)."""
    parser.add_argument(
        "--box-turns",
        type=int,
        choices=BOX_TURNS,
        default=1,
        help=f"average {whose} scores over the box turned by half (2) or quarter (4, square box) turns; "
        "1 = off",
    )
