"""Checkpoints that carry their config, and are checked against the code before they are used.

A checkpoint is a torch file holding plain data only (loaded with weights_only=True, so a file
cannot run code): the format tag, the model config, the weights, and what produced them (training
config, dataset manifest digest, metrics). Anything that does not match the network this code
builds raises CheckpointError naming the file and the mismatch.
"""

from __future__ import annotations

import io
import pickle
import zipfile
from pathlib import Path

import torch

from pack_affordance.model import ARCHITECTURE, AffordanceNet, ModelConfig
from pack_msgs_py.cloud_files import atomic_write

FORMAT = "pack_affordance/checkpoint"
VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt, or does not fit this code."""


def save_checkpoint(path: str | Path, model: AffordanceNet, info: dict | None = None, **extra) -> Path:
    """Write atomically: a reader never sees half a checkpoint. `extra` entries (optimizer state,
    epoch) are kept for resuming and ignored by load_checkpoint."""
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "model_config": model.config.to_dict(),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "info": info or {},
        **extra,
    }
    buf = io.BytesIO()
    torch.save(payload, buf)
    return atomic_write(path, lambda tmp: tmp.write_bytes(buf.getvalue()))


def read_checkpoint(path: str | Path) -> dict:
    """The raw checkpoint dict, with its format checked."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, OSError, pickle.UnpicklingError, zipfile.BadZipFile, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path} is corrupt or not a checkpoint: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {path} is not a {FORMAT} file")
    if payload.get("version") != VERSION:
        raise CheckpointError(
            f"checkpoint {path} has version {payload.get('version')}, this code reads {VERSION}"
        )
    for key in ("model_config", "state_dict"):
        if key not in payload:
            raise CheckpointError(f"checkpoint {path} has no {key}")
    return payload


def load_checkpoint(path: str | Path) -> tuple[AffordanceNet, dict]:
    """The model (in eval mode, on CPU) and the checkpoint's info."""
    payload = read_checkpoint(path)
    raw = payload["model_config"]
    if not isinstance(raw, dict) or raw.get("architecture") != ARCHITECTURE:
        got = raw.get("architecture") if isinstance(raw, dict) else None
        raise CheckpointError(
            f"checkpoint {path} is for architecture {got!r}, this code builds {ARCHITECTURE!r}"
        )
    try:
        config = ModelConfig.from_dict(raw)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path}: model config does not fit this code: {exc}") from exc
    model = AffordanceNet(config)
    state = payload["state_dict"]
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise CheckpointError(
            f"checkpoint {path}: weights do not match the network "
            f"(missing {missing[:3]}, unexpected {unexpected[:3]})"
        )
    for name, tensor in expected.items():
        if tuple(state[name].shape) != tuple(tensor.shape):
            raise CheckpointError(
                f"checkpoint {path}: {name} has shape {tuple(state[name].shape)}, "
                f"the network needs {tuple(tensor.shape)}"
            )
        if state[name].is_floating_point() and not torch.isfinite(state[name]).all():
            raise CheckpointError(f"checkpoint {path}: {name} holds NaN or infinite weights")
    model.load_state_dict(state)
    model.eval()
    return model, dict(payload.get("info", {}))


SHIPPED = ("developed", "baseline")  # checkpoints committed with the package (see checkpoints/MODEL_CARD.md)


def shipped_checkpoint(name: str) -> Path:
    """Path of a checkpoint shipped with the package: 'developed' (xyzrgb, semantic) or 'baseline'."""
    if name not in SHIPPED:
        raise CheckpointError(f"no shipped checkpoint {name!r}; choose one of {list(SHIPPED)}")
    return Path(__file__).resolve().parent / "checkpoints" / f"{name}.pt"


def resolve_checkpoint(name_or_path: str | Path) -> Path:
    """A shipped checkpoint's name, or a path to a checkpoint file."""
    return shipped_checkpoint(str(name_or_path)) if str(name_or_path) in SHIPPED else Path(name_or_path)
