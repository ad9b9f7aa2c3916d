"""Damaged checkpoints are refused at load, naming the file, the tensor and what is wrong (issue 37):
bit flips on disk (the checksum recorded at save, or the shipped checkpoints' sidecars), and NaN,
infinite, huge (3e38) or impossible weights (the finite-and-sane check), in a network or in one
ensemble member. Real torch, real files."""

from __future__ import annotations

import hashlib
import logging
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from affordance_helpers import SMALL

from pack_affordance.inference.predictor import AffordancePredictor
from pack_affordance.network.checkpoint import (
    CHECKSUM_KEY,
    MAX_ABS_WEIGHT,
    SHIPPED,
    CheckpointError,
    load_checkpoint,
    read_checkpoint,
    save_checkpoint,
    save_ensemble,
    shipped_checkpoint,
    sidecar_path,
    weights_digest,
    write_sidecar,
)
from pack_affordance.network.ensemble import EnsembleNet
from pack_affordance.network.model import AffordanceNet

LOGGER = "pack_affordance.network.checkpoint"


def copy_shipped(name: str, folder: Path, sidecar: bool = True) -> Path:
    """A copy of a shipped checkpoint (and its sidecar, if asked) in folder."""
    path = folder / f"{name}.pt"
    shutil.copy(shipped_checkpoint(name), path)
    if sidecar:
        shutil.copy(sidecar_path(shipped_checkpoint(name)), sidecar_path(path))
    return path


def with_weight(source: Path, out: Path, key: str, value: float, index: int = 0) -> Path:
    """The checkpoint re-saved by plain torch with one value of one tensor changed (no sidecar)."""
    payload = torch.load(source, weights_only=True)
    tensor = payload["state_dict"][key].clone()
    tensor.view(-1)[index] = value
    payload["state_dict"][key] = tensor
    torch.save(payload, out)
    return out


def flip_low_bit_of(path: Path, tensor: torch.Tensor) -> None:
    """Flip the lowest mantissa bit of the tensor's first value where the file holds it: a change
    of one unit in the last place, which no value check can see."""
    data = bytearray(path.read_bytes())
    at = data.find(tensor.contiguous().numpy().tobytes())
    assert at > 0, "the tensor's bytes are not in the file"
    data[at] ^= 0x01  # little endian: the first byte is the mantissa's lowest
    path.write_bytes(bytes(data))


def small_model(seed: int) -> AffordanceNet:
    torch.manual_seed(seed)
    return AffordanceNet(SMALL).eval()


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_checkpoints_load_checked_by_their_sidecars(name, caplog):
    path = shipped_checkpoint(name)
    assert sidecar_path(path).read_text().split() == [
        hashlib.sha256(path.read_bytes()).hexdigest(),
        path.name,
    ]
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        model, _ = load_checkpoint(path)
    assert not caplog.records  # verified: no "no checksum" warning
    largest = max(float(t.abs().max()) for t in model.state_dict().values() if t.is_floating_point())
    assert largest < MAX_ABS_WEIGHT / 100  # 36.3 (developed), 15.5 (baseline): the bound's wide margin
    assert CHECKSUM_KEY not in read_checkpoint(path)  # saved before checksums: the sidecar checks it


def test_a_bit_flipped_shipped_checkpoint_is_refused_naming_the_tensor(tmp_path):
    """Issue 37's damage: 4 KB XORed mid-file (1024 weights changed, up to 5e5)."""
    path = copy_shipped("developed", tmp_path)
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 4096] = bytes(b ^ 0xFF for b in data[mid : mid + 4096])
    path.write_bytes(bytes(data))
    refusal = (
        rf"checkpoint {re.escape(str(path))}: [\w.]+\.weight holds \d+ of \d+ values beyond \+-10000 "
        r"\(largest [-\d.e+]+ at \[\d+, \d+\]\): the weights are damaged; its bytes do not match "
        r"its sidecar developed\.pt\.sha256"
    )
    with pytest.raises(CheckpointError, match=refusal):
        load_checkpoint(path)
    with pytest.raises(CheckpointError, match=refusal):
        AffordancePredictor(path)
    sidecar_path(path).unlink()  # the same damage without the sidecar: the value check alone
    with pytest.raises(CheckpointError, match=r"values beyond \+-10000 .*the weights are damaged$"):
        load_checkpoint(path)


def test_a_flipped_bit_that_leaves_sane_values_is_refused_by_the_sidecar(tmp_path, caplog):
    path = copy_shipped("baseline", tmp_path)
    flip_low_bit_of(path, torch.load(path, weights_only=True)["state_dict"]["critic.2.weight"])
    with pytest.raises(
        CheckpointError,
        match=rf"checkpoint {re.escape(str(path))}: its bytes \(sha256 [0-9a-f]{{16}}\.\.\.\) do not match "
        r"its sidecar baseline\.pt\.sha256 \(6a9e134bb8989f1c\.\.\.\): the file is damaged",
    ):
        load_checkpoint(path)
    # With neither a recorded checksum nor a sidecar such damage cannot be seen: it loads, with a warning.
    sidecar_path(path).unlink()
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        load_checkpoint(path)
    assert [r.getMessage() for r in caplog.records] == [
        f"checkpoint {path} records no checksum (saved before checksums were) and has no baseline.pt.sha256 "
        "sidecar: damage to its weights cannot be detected beyond finite and sane values"
    ]


def test_a_malformed_sidecar_is_refused(tmp_path):
    path = copy_shipped("baseline", tmp_path)
    sidecar_path(path).write_text("not a digest\n")
    with pytest.raises(
        CheckpointError, match=r"baseline\.pt: its sidecar baseline\.pt\.sha256 holds no sha256"
    ):
        load_checkpoint(path)


@pytest.mark.parametrize(
    ("key", "value", "problem"),
    [
        ("critic.2.weight", 3e38, r"holds 1 of 64 values beyond \+-10000 \(largest 3e\+38 at \[0, 0\]\)"),
        ("critic.2.weight", -2e4, r"holds 1 of 64 values beyond \+-10000 \(largest -2e\+04 at \[0, 0\]\)"),
        (
            "scene.fp.0.tail.0.running_var",
            3e38,
            r"holds 1 of 256 values beyond \+-10000 \(largest 3e\+38 at \[0\]\)",
        ),
        ("critic.0.bias", float("nan"), r"holds NaN or infinite values \(1 NaN, 0 infinite of \d+\)"),
        ("critic.0.bias", float("-inf"), r"holds NaN or infinite values \(0 NaN, 1 infinite of \d+\)"),
        ("item.out.1.running_var", -0.5, r"holds 1 negative running variances \(smallest -0\.5\)"),
    ],
)
def test_a_bad_weight_is_refused_naming_the_tensor(tmp_path, key, value, problem):
    path = with_weight(shipped_checkpoint("developed"), tmp_path / "bad.pt", key, value)
    refusal = rf"checkpoint {re.escape(str(path))}: {re.escape(key)} {problem}: the weights are damaged$"
    with pytest.raises(CheckpointError, match=refusal):
        load_checkpoint(path)
    with pytest.raises(CheckpointError, match=refusal):
        read_checkpoint(path)  # what resuming a training run reads
    with pytest.raises(CheckpointError, match=refusal):
        AffordancePredictor(path)


def test_an_ensemble_with_one_bad_member_is_refused(tmp_path):
    a = copy_shipped("developed", tmp_path)
    b = with_weight(a, tmp_path / "b.pt", "critic.0.weight", 3e38, index=5)
    with pytest.raises(CheckpointError, match=r"b\.pt: critic\.0\.weight holds 1 of"):
        save_ensemble(tmp_path / "bad.pt", [a, b])  # a damaged source is refused when building one
    assert not (tmp_path / "bad.pt").exists()
    good = save_ensemble(tmp_path / "pair.pt", [a, with_weight(a, tmp_path / "c.pt", "critic.0.weight", 0.1)])
    assert isinstance(load_checkpoint(good)[0], EnsembleNet)
    payload = torch.load(good, weights_only=True)
    assert payload[CHECKSUM_KEY] == weights_digest(payload["state_dict"])
    bad = with_weight(good, tmp_path / "bad_pair.pt", "members.1.critic.0.weight", 3e38, index=5)
    refusal = (
        rf"checkpoint {re.escape(str(bad))} \(member 1\): critic\.0\.weight holds 1 of \d+ values beyond "
        r"\+-10000 \(largest 3e\+38 at \[0, 5\]\): the weights are damaged"
    )
    with pytest.raises(CheckpointError, match=refusal):
        load_checkpoint(bad)
    with pytest.raises(CheckpointError, match=refusal):
        AffordancePredictor(bad)
    nan = with_weight(good, tmp_path / "nan_pair.pt", "members.0.scene.out.1.running_mean", float("nan"))
    with pytest.raises(CheckpointError, match=r"\(member 0\): scene\.out\.1\.running_mean holds NaN"):
        load_checkpoint(nan)
    flip_low_bit_of(good, payload["state_dict"]["members.1.critic.2.weight"])  # sane, but not as saved
    with pytest.raises(CheckpointError, match=r"pair\.pt: its weights do not match the checksum recorded"):
        load_checkpoint(good)


def test_a_saved_checkpoint_records_its_checksum_and_refuses_a_flipped_bit(tmp_path, caplog):
    model = small_model(3)
    path = save_checkpoint(tmp_path / "m.pt", model, {"note": "test"}, epoch=1)
    raw = torch.load(path, weights_only=True)
    assert re.fullmatch(r"[0-9a-f]{64}", raw[CHECKSUM_KEY])
    assert raw[CHECKSUM_KEY] == weights_digest(model.state_dict())  # name, dtype, shape, bytes of each
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        back, info = load_checkpoint(path)
    assert not caplog.records and info == {"note": "test"}
    for a, b in zip(back.state_dict().values(), model.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    changed = {**model.state_dict(), "critic.2.bias": model.state_dict()["critic.2.bias"].double()}
    assert weights_digest(changed) != raw[CHECKSUM_KEY]  # the dtype counts, not only the bytes
    flip_low_bit_of(path, raw["state_dict"]["critic.2.weight"])
    refusal = (
        rf"checkpoint {re.escape(str(path))}: its weights do not match the checksum recorded when it was "
        r"saved \(sha256 [0-9a-f]{16}\.\.\., recorded [0-9a-f]{16}\.\.\.\): the file is damaged"
    )
    with pytest.raises(CheckpointError, match=refusal):
        load_checkpoint(path)
    with pytest.raises(CheckpointError, match=refusal):
        read_checkpoint(path)


def test_saving_over_a_checkpoint_with_a_sidecar_rewrites_the_sidecar(tmp_path):
    path = save_checkpoint(tmp_path / "m.pt", small_model(1))
    write_sidecar(path)
    save_checkpoint(path, small_model(2))  # new bytes: the old sidecar would refuse them
    assert load_checkpoint(path)[0] is not None
    assert sidecar_path(path).read_text().split()[1] == "m.pt"


def test_checkpoints_saved_by_training_round_trip_with_their_checksum(tiny_dataset, tmp_path):
    from pack_affordance.training.data import load_dataset, split_scenes
    from pack_affordance.training.loop import TrainConfig, train

    data, scene_shard = load_dataset(tiny_dataset, progress=False)
    train_idx, val_idx = split_scenes(scene_shard)
    out = tmp_path / "run"
    config = TrainConfig(epochs=1, batch_scenes=3)
    train(data.subset(train_idx), data.subset(val_idx), SMALL, config, out, {}, progress=False)
    for name in ("best.pt", "last.pt"):  # best.pt saved again with its fitted threshold
        raw = read_checkpoint(out / name)  # verified: values and the recorded checksum
        assert raw[CHECKSUM_KEY] == weights_digest(raw["state_dict"]), name
        assert load_checkpoint(out / name)[0].config == SMALL
    assert "threshold" in load_checkpoint(out / "best.pt")[1]
    assert "optimizer" in read_checkpoint(out / "last.pt")  # what --resume reads


@pytest.mark.dds
def test_the_affordance_node_refuses_to_start_on_a_damaged_checkpoint(tmp_path):
    bad = with_weight(shipped_checkpoint("developed"), tmp_path / "bad.pt", "critic.2.weight", 3e38)
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(90 + os.getpid() % 10),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
    }
    res = subprocess.run(
        [sys.executable, "-m", "pack_affordance.affordance_node", "--ros-args", "-p", f"checkpoint:={bad}"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    out = res.stdout + res.stderr
    assert res.returncode == 1, out
    assert [line for line in out.splitlines() if str(bad) in line] == [
        f"[FATAL] checkpoint {bad}: critic.2.weight holds 1 of 64 values beyond +-10000 (largest 3e+38 at "
        "[0, 0]): the weights are damaged"
    ], out
    assert "Traceback" not in out
