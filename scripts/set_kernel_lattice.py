#!/usr/bin/env python3
"""A checkpoint's network with the kernel reading its scene through a lattice (or exactly again).

`ModelConfig.kernel_lattice` changes how the kernel points find their scene features
(pack_affordance.network.lattice), not the weights: a network trained with the exact read keeps its
weights and reads through the lattice, and the validation metrics say whether that changed what
it learned. With --validate both reads are validated on the dataset's held-out scenes and the
figures are stored in the new checkpoint's info (`kernel_lattice`), beside the source checkpoint's
sha256; the training run's own info is kept as it was.

    .venv/bin/python scripts/set_kernel_lattice.py developed --spacing 0.02 --validate data/variety \\
        --out packages/pack_affordance/pack_affordance/checkpoints/developed.pt
"""

from __future__ import annotations

import argparse
import hashlib
import tempfile
from pathlib import Path

from pack_affordance.cli.validate import validate
from pack_affordance.network.checkpoint import load_checkpoint, resolve_checkpoint, save_checkpoint
from pack_affordance.network.model import with_kernel_lattice


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("checkpoint", help="shipped name or checkpoint path")
    parser.add_argument(
        "--spacing", type=float, required=True, help="lattice spacing in metres (0: exact read)"
    )
    parser.add_argument(
        "--out", required=True, help="the new checkpoint (may be the source: written atomically)"
    )
    parser.add_argument(
        "--validate", metavar="DATASET", help="validate both reads on this dataset's held-out scenes"
    )
    args = parser.parse_args()
    source = resolve_checkpoint(args.checkpoint)
    model, info = load_checkpoint(source)
    changed = with_kernel_lattice(model, args.spacing)
    record = {
        "spacing": args.spacing,
        "weights_from": str(source),
        "weights_sha256": hashlib.sha256(source.read_bytes()).hexdigest(),
        "read_before": model.config.kernel_lattice,
    }
    info.pop("kernel_lattice", None)
    if args.validate:
        with tempfile.TemporaryDirectory() as tmp:
            trial = save_checkpoint(Path(tmp) / "changed.pt", changed, info)
            before = validate(args.validate, str(source))["overall"]
            after = validate(args.validate, str(trial))["overall"]
        record["validation"] = {"dataset": args.validate, "before": before, "after": after}
        for key in ("accuracy", "f1", "ap", "loss"):
            print(f"{key:9s} {before[key]:.4f} -> {after[key]:.4f}")
    path = save_checkpoint(args.out, changed, {**info, "kernel_lattice": record})
    print(f"wrote {path}: kernel_lattice {args.spacing} (read before: {record['read_before']})")


if __name__ == "__main__":
    main()
