#!/usr/bin/env python3
"""Several trained checkpoints as one ensemble checkpoint: the mean of their logits.

The members keep their weights; the new checkpoint holds each one's config and weights and names
its source (path, sha256, the training run's info). It loads wherever a checkpoint does (the
affordance node's `checkpoint`, `evaluate_affordance --developed`, `validate_affordance`), and
each prediction costs one scene backbone and kernel pass per member (pack_affordance.network.ensemble).

    .venv/bin/python scripts/make_ensemble.py developed out/train/developed_seed1/best.pt \\
        --out out/ensemble.pt --validate data/variety
"""

from __future__ import annotations

import argparse
import sys

from pack_affordance.cli.validate import validate
from pack_affordance.network.checkpoint import CheckpointError, resolve_checkpoint, save_ensemble


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("members", nargs="+", help="shipped names or checkpoint paths (two or more)")
    parser.add_argument("--out", required=True, help="the ensemble checkpoint (written atomically)")
    parser.add_argument(
        "--validate", metavar="DATASET", help="validate each member and the ensemble on its held-out scenes"
    )
    args = parser.parse_args()
    sources = [resolve_checkpoint(m) for m in args.members]
    try:
        path = save_ensemble(args.out, sources, {"members_given_as": list(args.members)})
    except CheckpointError as exc:
        sys.exit(f"make_ensemble: {exc}")
    print(f"ensemble of {len(sources)} checkpoints: {path}")
    if args.validate:
        for name, checkpoint in [*zip(args.members, map(str, sources)), ("ensemble", str(path))]:
            m = validate(args.validate, checkpoint, progress=False)["overall"]
            print(f"{name}: AP {m['ap']:.4f}, accuracy {m['accuracy']:.4f}, F1 {m['f1']:.4f}")


if __name__ == "__main__":
    main()
