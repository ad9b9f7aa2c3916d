"""Checkpoints that carry their config, and are checked against the code before they are used.

A checkpoint is a torch file holding plain data only (loaded with weights_only=True, so a file
cannot run code): the format tag, the model config, the weights, and what produced them (training
config, dataset manifest digest, metrics). Anything that does not match the network this code
builds raises CheckpointError naming the file and the mismatch. An ensemble checkpoint
(save_ensemble) holds its members' configs and weights the same way, each member checked alike.

Damaged weights are refused when a checkpoint is read (read_checkpoint, and so load_checkpoint,
AffordancePredictor and the affordance node), with the file, the tensor and what is wrong:

- every floating tensor of the weights (BatchNorm running statistics included) must be finite and
  within +-MAX_ABS_WEIGHT, and a BatchNorm running variance must not be negative;
- the weights' checksum (weights_digest: sha256 over each tensor's name, dtype, shape and bytes),
  recorded in the checkpoint by save_checkpoint and save_ensemble, must match the weights read;
- a checkpoint saved before checksums were recorded (the shipped ones) is checked against its
  sidecar `<name>.pt.sha256` (the sha256 of the file's bytes, as sha256sum writes it) when there is
  one; with neither, it loads with a logged warning (only the value checks above guard it).
"""

from __future__ import annotations

import hashlib
import io
import logging
import pickle
import re
import zipfile
from pathlib import Path

import numpy as np
import torch

from pack_affordance.network.ensemble import EnsembleNet
from pack_affordance.network.model import ARCHITECTURE, AffordanceNet, ModelConfig
from pack_msgs_py.cloud_files import atomic_write

FORMAT = "pack_affordance/checkpoint"
VERSION = 1
# The model_config architecture tag of a checkpoint that holds an ensemble of networks.
ENSEMBLE_ARCHITECTURE = "pack_affordance/ensemble"
# The payload key of the weights' checksum (weights_digest of its state_dict), recorded at save.
CHECKSUM_KEY = "weights_sha256"
# A checkpoint's sidecar is <file>.sha256: the sha256 of the file's bytes (for checkpoints saved
# before CHECKSUM_KEY was recorded: the shipped ones).
SIDECAR_SUFFIX = ".sha256"
# The largest magnitude a weight or buffer may hold. The shipped networks' largest are 1.50 (a
# weight) and 36.3 (a BatchNorm running variance; running means reach 9.5): 1e4 leaves a margin of
# about 275x over anything trained here, while damage shows far beyond it (a flipped exponent bit
# gives 1e5..3e38; 3e38 overflows float32 in the first layer and every score becomes NaN).
MAX_ABS_WEIGHT = 1e4

log = logging.getLogger(__name__)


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
    return _write(path, payload)


def _write(path: str | Path, payload: dict) -> Path:
    """Record the weights' checksum and write atomically; a sidecar already next to the file is
    rewritten for the new bytes (it would refuse them otherwise)."""
    payload[CHECKSUM_KEY] = weights_digest(payload["state_dict"])
    buf = io.BytesIO()
    torch.save(payload, buf)
    data = buf.getvalue()
    path = atomic_write(path, lambda tmp: tmp.write_bytes(data))
    if sidecar_path(path).is_file():
        write_sidecar(path, data)
    return path


def weights_digest(state: dict) -> str:
    """sha256 over every tensor of a state dict: its name, dtype, shape and bytes, in key order."""
    h = hashlib.sha256()
    for name, tensor in state.items():
        if not isinstance(tensor, torch.Tensor):
            raise CheckpointError(f"weight {name!r} is a {type(tensor).__name__}, not a tensor")
        flat = tensor.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy()
        h.update(f"{name}\0{tensor.dtype}\0{tuple(tensor.shape)}\0{flat.nbytes}\0".encode())
        h.update(flat)
    return h.hexdigest()


def sidecar_path(path: str | Path) -> Path:
    """<checkpoint>.sha256: the sha256 of a checkpoint file's bytes."""
    path = Path(path)
    return path.with_name(path.name + SIDECAR_SUFFIX)


def write_sidecar(path: str | Path, data: bytes | None = None) -> Path:
    """Write <path>.sha256 for the file's bytes (`data`, or the file as it is), as sha256sum does."""
    path = Path(path)
    digest = hashlib.sha256(path.read_bytes() if data is None else data).hexdigest()
    text = f"{digest}  {path.name}\n"
    return atomic_write(sidecar_path(path), lambda tmp: tmp.write_text(text))


def _sidecar_digest(path: Path) -> str | None:
    """The digest a checkpoint's sidecar records; None if it has none."""
    sidecar = sidecar_path(path)
    if not sidecar.is_file():
        return None
    fields = sidecar.read_text(errors="replace").split()
    if not fields or not re.fullmatch(r"[0-9a-f]{64}", fields[0].lower()):
        raise CheckpointError(f"checkpoint {path}: its sidecar {sidecar.name} holds no sha256 digest")
    return fields[0].lower()


def read_checkpoint(path: str | Path) -> dict:
    """The raw checkpoint dict, with its format checked and its weights verified (sane values,
    then the recorded checksum or the sidecar)."""
    payload, sidecar = _read(path)
    _check_values(path, payload, sidecar)
    _check_checksum(path, payload, sidecar)
    return payload


def _read(path: str | Path) -> tuple[dict, tuple[str, str] | None]:
    """The raw checkpoint dict, format checked, and (the sidecar's digest, the file's) where the
    file has a sidecar."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    data = path.read_bytes()
    wanted = _sidecar_digest(path)
    sidecar = None if wanted is None else (wanted, hashlib.sha256(data).hexdigest())
    try:
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, OSError, pickle.UnpicklingError, zipfile.BadZipFile, ValueError) as exc:
        damaged = (
            f" (its bytes do not match {sidecar_path(path).name})" if sidecar and wanted != sidecar[1] else ""
        )
        raise CheckpointError(f"checkpoint {path} is corrupt or not a checkpoint{damaged}: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {path} is not a {FORMAT} file")
    if payload.get("version") != VERSION:
        raise CheckpointError(
            f"checkpoint {path} has version {payload.get('version')}, this code reads {VERSION}"
        )
    for key in ("model_config", "state_dict"):
        if key not in payload:
            raise CheckpointError(f"checkpoint {path} has no {key}")
    if not isinstance(payload["state_dict"], dict):
        raise CheckpointError(f"checkpoint {path}: state_dict is a {type(payload['state_dict']).__name__}")
    return payload, sidecar


def check_weight_values(path: str | Path, payload: dict) -> None:
    """Refuse weights no trained network holds: NaN, infinite, beyond +-MAX_ABS_WEIGHT, or a
    negative BatchNorm running variance; the error names the file, the member and the tensor."""
    ensemble = _is_ensemble(payload["model_config"])
    for key, tensor in payload["state_dict"].items():
        where, name = f"checkpoint {path}", key
        if ensemble and (m := re.match(r"members\.(\d+)\.(.+)", key)):
            where, name = f"checkpoint {path} (member {m.group(1)})", m.group(2)
        if not isinstance(tensor, torch.Tensor):
            raise CheckpointError(f"{where}: weight {name} is a {type(tensor).__name__}, not a tensor")
        if not tensor.is_floating_point() or tensor.numel() == 0:
            continue
        negative_var = name.endswith("running_var") and float(tensor.min()) < 0
        if float(tensor.abs().max()) <= MAX_ABS_WEIGHT and not negative_var:  # NaN fails this too
            continue
        values = tensor.detach().double()  # a bad tensor: say what is wrong with it
        nan, inf = int(values.isnan().sum()), int(values.isinf().sum())
        if nan or inf:
            raise CheckpointError(
                f"{where}: {name} holds NaN or infinite values ({nan} NaN, {inf} infinite of "
                f"{tensor.numel()}): the weights are damaged"
            )
        magnitude = values.abs()
        over = int((magnitude > MAX_ABS_WEIGHT).sum())
        if over:
            flat = int(magnitude.argmax())
            at = tuple(int(i) for i in np.unravel_index(flat, tuple(tensor.shape)))
            raise CheckpointError(
                f"{where}: {name} holds {over} of {tensor.numel()} values beyond +-{MAX_ABS_WEIGHT:g} "
                f"(largest {float(values.reshape(-1)[flat]):.4g} at {list(at)}): the weights are damaged"
            )
        if negative_var:
            raise CheckpointError(
                f"{where}: {name} holds {int((values < 0).sum())} negative running variances (smallest "
                f"{float(values.min()):.4g}): the weights are damaged"
            )


def _check_values(path: str | Path, payload: dict, sidecar: tuple[str, str] | None) -> None:
    """check_weight_values, saying also when the file's bytes do not match its sidecar (damage on
    disk, not a network that diverged in training)."""
    try:
        check_weight_values(path, payload)
    except CheckpointError as exc:
        if sidecar is None or sidecar[0] == sidecar[1]:
            raise
        raise CheckpointError(
            f"{exc}; its bytes do not match its sidecar {sidecar_path(path).name}"
        ) from None


def _check_checksum(path: str | Path, payload: dict, sidecar: tuple[str, str] | None) -> None:
    """The checksum recorded at save against the weights read, and the sidecar (if any) against
    the file's bytes; a checkpoint with neither loads with a warning."""
    path = Path(path)
    recorded = payload.get(CHECKSUM_KEY)
    if recorded is not None:
        got = weights_digest(payload["state_dict"])
        if recorded != got:
            raise CheckpointError(
                f"checkpoint {path}: its weights do not match the checksum recorded when it was saved "
                f"(sha256 {got[:16]}..., recorded {str(recorded)[:16]}...): the file is damaged or "
                "its weights were changed"
            )
    if sidecar is not None:
        wanted, file_digest = sidecar
        if file_digest != wanted:
            raise CheckpointError(
                f"checkpoint {path}: its bytes (sha256 {file_digest[:16]}...) do not match its sidecar "
                f"{sidecar_path(path).name} ({wanted[:16]}...): the file is damaged or was replaced"
            )
    elif recorded is None:
        log.warning(
            "checkpoint %s records no checksum (saved before checksums were) and has no %s sidecar: "
            "damage to its weights cannot be detected beyond finite and sane values",
            path,
            sidecar_path(path).name,
        )


def _is_ensemble(raw: object) -> bool:
    return isinstance(raw, dict) and raw.get("architecture") == ENSEMBLE_ARCHITECTURE


def load_checkpoint(path: str | Path) -> tuple[AffordanceNet | EnsembleNet, dict]:
    """The model (in eval mode, on CPU) and the checkpoint's info: an AffordanceNet, or an
    EnsembleNet for a checkpoint written by save_ensemble. Damaged weights raise CheckpointError:
    the values are checked first, then the networks' shapes (a mismatch names the tensor), then the
    checksum."""
    payload, sidecar = _read(path)
    _check_values(path, payload, sidecar)
    raw = payload["model_config"]
    state = payload["state_dict"]
    if _is_ensemble(raw):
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
    _check_checksum(path, payload, sidecar)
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
    return _write(path, payload)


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
