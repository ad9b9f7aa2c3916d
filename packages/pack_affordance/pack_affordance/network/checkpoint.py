"""Checkpoints that carry their config, and are checked against the code before they are used.

A checkpoint is a torch file holding plain data only (loaded with weights_only=True, so a file
cannot run code): the format tag, the model config, the weights, and what produced them (training
config, dataset manifest digest, metrics). Anything that does not match the network this code
builds raises CheckpointError naming the file and the mismatch. An ensemble checkpoint
(save_ensemble) holds its members' configs and weights the same way, each member checked alike.
"""

from __future__ import annotations

import hashlib
import io
import pickle
import zipfile
from pathlib import Path

import torch

from pack_affordance.network.ensemble import EnsembleNet
from pack_affordance.network.model import ARCHITECTURE, AffordanceNet, ModelConfig
from pack_msgs_py.cloud_files import atomic_write

FORMAT = "pack_affordance/checkpoint"
VERSION = 1
# The model_config architecture tag of a checkpoint that holds an ensemble of networks.
ENSEMBLE_ARCHITECTURE = "pack_affordance/ensemble"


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


def load_checkpoint(path: str | Path) -> tuple[AffordanceNet | EnsembleNet, dict]:
    """The model (in eval mode, on CPU) and the checkpoint's info: an AffordanceNet, or an
    EnsembleNet for a checkpoint written by save_ensemble."""
    payload = read_checkpoint(path)
    raw = payload["model_config"]
    state = payload["state_dict"]
    if isinstance(raw, dict) and raw.get("architecture") == ENSEMBLE_ARCHITECTURE:
        configs = raw.get("members")
        if not isinstance(configs, list) or len(configs) < 2:
            raise CheckpointError(f"checkpoint {path}: an ensemble needs the configs of two or more members")
        members = []
        for i, member_config in enumerate(configs):
            prefix = f"members.{i}."
            member_state = {k[len(prefix) :]: v for k, v in state.items() if k.startswith(prefix)}
            members.append(_network(f"{path} (member {i})", member_config, member_state))
        try:
            model: AffordanceNet | EnsembleNet = EnsembleNet(members)
        except ValueError as exc:
            raise CheckpointError(f"checkpoint {path}: {exc}") from exc
        prefixes = tuple(f"members.{i}." for i in range(len(configs)))
        stray = sorted(k for k in state if not k.startswith(prefixes))
        if stray:
            raise CheckpointError(f"checkpoint {path}: weights of no member ({stray[:3]})")
    else:
        model = _network(path, raw, state)
    model.eval()
    return model, dict(payload.get("info", {}))


def _network(path: str | Path, raw: object, state: dict) -> AffordanceNet:
    """One network from its config dict and weights, each checked against this code."""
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
    return model


def save_ensemble(path: str | Path, sources: list[str | Path], info: dict | None = None) -> Path:
    """One checkpoint holding the networks of these checkpoints, scoring as the mean of their
    logits (pack_affordance.network.ensemble). Its info names each source (path, sha256, its own info)."""
    if len(sources) < 2:
        raise CheckpointError(f"an ensemble needs at least two checkpoints, got {len(sources)}")
    members, described = [], []
    for source in sources:
        model, member_info = load_checkpoint(source)
        if isinstance(model, EnsembleNet):
            raise CheckpointError(f"checkpoint {source} is an ensemble already; list its members instead")
        members.append(model)
        digest = hashlib.sha256(Path(source).read_bytes()).hexdigest()
        described.append({"path": str(source), "sha256": digest, "info": member_info})
    try:
        ensemble = EnsembleNet(members)
    except ValueError as exc:
        raise CheckpointError(f"checkpoints {[str(s) for s in sources]}: {exc}") from exc
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "model_config": {
            "architecture": ENSEMBLE_ARCHITECTURE,
            "members": [m.config.to_dict() for m in members],
        },
        "state_dict": {k: v.detach().cpu() for k, v in ensemble.state_dict().items()},
        "info": {**(info or {}), **_shared_labels(described), "ensemble": described},
    }
    buf = io.BytesIO()
    torch.save(payload, buf)
    return atomic_write(path, lambda tmp: tmp.write_bytes(buf.getvalue()))


def _shared_labels(described: list[dict]) -> dict:
    """The training labels every member was trained on, as a checkpoint's info has them (so
    validation relabels an ensemble of baselines as it does a baseline); nothing if they differ."""
    labels = {
        (d["info"].get("data", {}).get("labels"), bool(d["info"].get("data", {}).get("relabelled")))
        for d in described
    }
    if len(labels) != 1 or next(iter(labels))[0] is None:
        return {}
    ((name, relabelled),) = labels
    return {"data": {"labels": name, "relabelled": relabelled}}


SHIPPED = ("developed", "baseline")  # checkpoints committed with the package (see checkpoints/MODEL_CARD.md)


def shipped_checkpoint(name: str) -> Path:
    """Path of a checkpoint shipped with the package: 'developed' (xyzrgb, semantic) or 'baseline'."""
    if name not in SHIPPED:
        raise CheckpointError(f"no shipped checkpoint {name!r}; choose one of {list(SHIPPED)}")
    return Path(__file__).resolve().parents[1] / "checkpoints" / f"{name}.pt"


def resolve_checkpoint(name_or_path: str | Path) -> Path:
    """A shipped checkpoint's name, or a path to a checkpoint file."""
    return shipped_checkpoint(str(name_or_path)) if str(name_or_path) in SHIPPED else Path(name_or_path)
