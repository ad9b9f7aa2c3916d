"""train_affordance and predict_affordance as a user runs them: real processes, real files."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from affordance_helpers import SMALL
from PIL import Image

from pack_msgs_py.cloud_files import CloudFile, save_cloud

BIN = Path(sys.executable).parent


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / args[0]), *args[1:]], capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def small_config(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cfg") / "small.yaml"
    model = json.loads(json.dumps(SMALL.to_dict()))
    path.write_text(yaml.safe_dump({"model": model, "train": {"epochs": 1, "batch_scenes": 3}}))
    return path


@pytest.fixture(scope="module")
def trained(tiny_dataset, small_config, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("train") / "run"
    r = run(
        "train_affordance", str(tiny_dataset), "--config", str(small_config), "--out", str(out), "--quiet"
    )
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["train_trials"] == 72 and summary["val_trials"] == 8
    return out


def test_training_writes_checkpoints_log_and_curves(trained):
    for name in ("best.pt", "last.pt", "log.csv", "curves.png", "summary.json"):
        assert (trained / name).is_file(), name
    rows = list(csv.DictReader(open(trained / "log.csv")))
    assert len(rows) == 1 and 0 <= float(rows[0]["val_ap"]) <= 1
    assert Image.open(trained / "curves.png").size[0] > 500


def test_training_resumes_exactly_where_it_stopped(trained, tiny_dataset, small_config, tmp_path):
    """One epoch, then --resume to two, gives the same log as two epochs without a stop."""
    cfg = yaml.safe_load(small_config.read_text())
    cfg["train"]["epochs"] = 2
    two = tmp_path / "two.yaml"
    two.write_text(yaml.safe_dump(cfg))
    straight = tmp_path / "straight"
    r = run("train_affordance", str(tiny_dataset), "--config", str(two), "--out", str(straight), "--quiet")
    assert r.returncode == 0, r.stderr
    stopped = tmp_path / "stopped"
    stopped.mkdir()
    resume = ("--resume", "--quiet")
    for name in ("last.pt", "best.pt", "log.csv"):
        (stopped / name).write_bytes((trained / name).read_bytes())
    r = run("train_affordance", str(tiny_dataset), "--config", str(two), "--out", str(stopped), *resume)
    assert r.returncode == 0, r.stderr
    a = list(csv.DictReader(open(straight / "log.csv")))
    b = list(csv.DictReader(open(stopped / "log.csv")))
    assert len(a) == len(b) == 2
    for key in ("train_loss", "val_loss", "val_ap", "val_f1"):
        assert [row[key] for row in a] == [row[key] for row in b], key
    cfg["train"]["lr"] = 0.01
    two.write_text(yaml.safe_dump(cfg))
    r = run("train_affordance", str(tiny_dataset), "--config", str(two), "--out", str(stopped), *resume)
    assert r.returncode == 2 and "another config" in r.stderr


def test_a_run_started_before_a_config_field_existed_still_resumes(
    trained, tiny_dataset, small_config, tmp_path
):
    """A field added to ModelConfig or TrainConfig since a run began counts as its default on
    --resume (a budget-stopped run is resumed to fit its threshold), not as another config."""
    import torch

    old = tmp_path / "old"
    old.mkdir()
    for name in ("best.pt", "log.csv"):
        (old / name).write_bytes((trained / name).read_bytes())
    last = torch.load(trained / "last.pt", weights_only=True)
    del last["model_config"]["semantic_aux"], last["train_config"]["semantic_weight"]
    del last["train_config"]["augment"]["box_turns"]
    torch.save(last, old / "last.pt")
    r = run(
        "train_affordance",
        str(tiny_dataset),
        "--config",
        str(small_config),
        "--out",
        str(old),
        "--resume",
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["threshold"] > 0


def test_a_time_budget_stops_training_between_epochs_and_resumes_with_more(
    tiny_dataset, small_config, tmp_path
):
    """budget_minutes (the README's 60 min per model): no epoch starts that would end past it, the
    run still fits its threshold and writes its summary, and --resume with a larger budget goes on."""
    cfg = yaml.safe_load(small_config.read_text())
    cfg["train"]["epochs"] = 3
    three = tmp_path / "three.yaml"
    three.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "budget"
    argv = ["train_affordance", str(tiny_dataset), "--config", str(three), "--out", str(out), "--quiet"]
    r = run(*argv, "--budget-minutes", "0")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["epochs_run"] == 1 and summary["stopped_by_budget"] and summary["threshold"] > 0
    assert len(list(csv.DictReader(open(out / "log.csv")))) == 1
    r = run(*argv, "--budget-minutes", "600", "--resume")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["epochs_run"] == 3 and not summary["stopped_by_budget"]
    r = run(*argv, "--budget-minutes", "-1")
    assert r.returncode == 2 and "budget_minutes must be 0 or more" in r.stderr


def test_training_on_several_datasets_holds_out_shards_of_each(tiny_dataset, small_config, tmp_path):
    """Two datasets train as one: both datasets' trials, every 10th shard of each held out, and
    the checkpoint names its data by one digest over both manifests, with each dataset listed."""
    import shutil

    second = tmp_path / "second"
    shutil.copytree(tiny_dataset, second)
    out = tmp_path / "run"
    r = run(
        "train_affordance",
        *(str(tiny_dataset), str(second)),
        *("--config", str(small_config), "--out", str(out), "--quiet"),
    )
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["train_trials"] == 2 * 72 and summary["val_trials"] == 2 * 8
    data = summary["data"]
    assert [part["dataset"] for part in data["parts"]] == [str(tiny_dataset), str(second)]
    digests = {part["manifest_sha256"] for part in data["parts"]}
    assert len(data["manifest_sha256"]) == 64 and data["manifest_sha256"] not in digests
    assert data["labels"] == "semantic" and not data["relabelled"]


def test_concatenated_trial_sets_keep_every_scene_its_item(tiny_dataset):
    from pack_affordance.training.data import concat_trial_sets, load_dataset

    data, _ = load_dataset(tiny_dataset, progress=False)
    halves = [data.subset(np.arange(5, 10)), data.subset(np.arange(0, 5))]
    joined = concat_trial_sets(halves)
    order = np.r_[5:10, 0:5]
    assert np.array_equal(joined.scene_xyz, data.scene_xyz[order])
    assert [joined.item_names[i] for i in joined.scene_item] == [
        data.item_names[i] for i in data.scene_item[order]
    ]
    for new, old in enumerate(order):
        a, b = joined.trials_of(new), data.trials_of(old)
        assert np.array_equal(joined.label[a], data.label[b])
        assert np.array_equal(joined.trial_xyz[a], data.trial_xyz[b])


def test_training_reports_bad_input(tiny_dataset, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("model: [1, 2\n")
    r = run("train_affordance", str(tiny_dataset), "--config", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "not valid YAML" in r.stderr
    bad.write_text("model:\n  f9: 3\n")
    r = run("train_affordance", str(tiny_dataset), "--config", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "unknown model config keys ['f9']" in r.stderr
    r = run("train_affordance", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "error:" in r.stderr


@pytest.fixture(scope="module")
def scene_file(sim, tmp_path_factory) -> Path:
    sim.reset(11, ["cracker_box", "orange"], "semantic")
    cloud = sim.observe(seed=11).cloud
    return save_cloud(tmp_path_factory.mktemp("scene") / "scene.npz", CloudFile(cloud.xyz, cloud.rgb))


def test_predict_writes_heatmap_best_json_and_png(trained, scene_file, tmp_path):
    out = tmp_path / "pred"
    r = run(
        "predict_affordance", str(scene_file), "--item", "apple", "--checkpoint", str(trained / "best.pt"),
        "--out", str(out), "--yaws", "0,90", "--top-k", "3", "--box-turns", "2",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    best = json.loads((out / "best.json").read_text())
    assert best["best"] == result["best"] and len(best["top_k"]) == 3 and best["box_turns"] == 2
    assert best["best"]["yaw"] in (0.0, round(float(__import__("math").pi / 2), 5))
    import numpy as np

    with np.load(out / "heatmap.npz") as h:
        assert h["scores"].shape == (10000,) and int(np.argmax(h["scores"])) == best["best"]["index"]
    assert Image.open(out / "heatmap.png").size[0] > 800


def test_predict_reports_bad_input(trained, scene_file, tmp_path):
    ckpt = str(trained / "best.pt")
    r = run(
        "predict_affordance",
        str(scene_file),
        "--item",
        "durian",
        "--checkpoint",
        ckpt,
        "--out",
        str(tmp_path),
    )
    assert r.returncode == 2 and "durian" in r.stderr
    broken = tmp_path / "broken.pt"
    broken.write_bytes(b"\x00" * 100)
    r = run("predict_affordance", str(scene_file), "--item", "apple", "--checkpoint", str(broken))
    assert r.returncode == 2 and "corrupt" in r.stderr
    r = run("predict_affordance", str(tmp_path / "none.npz"), "--item", "apple", "--checkpoint", ckpt)
    assert r.returncode == 2 and "does not exist" in r.stderr
    r = run("predict_affordance", str(scene_file), "--item", "apple", "--checkpoint", ckpt, "--yaws", "north")
    assert r.returncode == 2 and "--yaws" in r.stderr
    assert not (tmp_path / "heatmap.npz").exists()


def test_validate_reports_held_out_metrics_per_item_and_clause(trained, tiny_dataset, tmp_path):
    r = run("validate_affordance", str(tiny_dataset), "--checkpoint", str(trained / "best.pt"), "--json")
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert report["scenes"] == 1 and report["overall"]["count"] == 8
    assert report["threshold"] is not None  # fitted on the training scenes at the end of training
    assert sum(c["count"] for c in report["per_clause"].values()) == 8
    assert sum(m["count"] for m in report["per_item"].values()) == 8
    r = run(
        "validate_affordance", str(tiny_dataset), "--checkpoint", str(trained / "best.pt"), "--all-scenes"
    )
    assert r.returncode == 0 and "(10 scenes, 80 trials" in r.stdout and "rule clause" in r.stdout
    r = run("validate_affordance", str(tmp_path), "--checkpoint", str(trained / "best.pt"))
    assert r.returncode == 2 and "error:" in r.stderr


def test_training_refuses_data_with_one_class_only(tiny_dataset, tmp_path):
    """No positive validation trial: the AP is undefined and no epoch could ever be best, so the
    run stops at once with the reason instead of ending in 'best.pt does not exist'."""
    import dataclasses

    import numpy as np

    from pack_affordance.network.model import ModelConfig
    from pack_affordance.training.data import load_dataset
    from pack_affordance.training.loop import TrainConfig, train

    data, _ = load_dataset(tiny_dataset, progress=False)
    negative = dataclasses.replace(data, label=np.zeros_like(data.label))
    with pytest.raises(ValueError, match="validation scenes hold 0 positive trials"):
        train(data, negative, ModelConfig(), TrainConfig(epochs=1), tmp_path / "o", {}, progress=False)
    assert not (tmp_path / "o").exists()
