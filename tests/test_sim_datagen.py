"""Interaction data generation for real: tiny datasets end to end, determinism across worker
counts, resume after a kill, and refusal of corrupt or foreign shards."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pack_sim.datagen.dataset import DatasetConfig, DatasetError, DatasetReader, shard_name
from pack_sim.datagen.generator import acting_item_for, generate_dataset
from pack_sim.plausibility import CLAUSES

TINY = DatasetConfig(
    labels="semantic",
    scenes=4,
    trials_per_scene=4,
    shard_size=1,
    n_points=1500,
    m_points=400,
    seed=7,
    empty_fraction=0.25,
)
BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("data") / "one"
    generate_dataset(TINY, out, workers=1, progress=False)
    return out


def load_all(folder: Path) -> list[dict[str, np.ndarray]]:
    return list(DatasetReader(folder))


def assert_same_shards(a: Path, b: Path) -> None:
    ma = json.loads((a / "manifest.json").read_text())
    mb = json.loads((b / "manifest.json").read_text())
    assert [s["sha256"] for s in ma["shards"]] == [s["sha256"] for s in mb["shards"]]
    for x, y in zip(load_all(a), load_all(b)):
        assert x.keys() == y.keys()
        for key in x:
            np.testing.assert_array_equal(x[key], y[key], err_msg=key)


def test_tiny_generation_end_to_end(one_worker):
    assert DatasetReader(one_worker).config == TINY
    manifest = json.loads((one_worker / "manifest.json").read_text())
    assert manifest["complete"] and manifest["totals"]["scenes"] == 4 and manifest["totals"]["trials"] == 16
    assert manifest["config"]["labels"] == "semantic" and manifest["code_version"]
    shards = load_all(one_worker)
    assert len(shards) == 4
    for arrays in shards:
        assert arrays["scene_xyz"].shape == (1, 1500, 3) and arrays["item_xyz"].shape[1:] == (400, 3)
        np.testing.assert_array_equal(arrays["label"], arrays["stable"] & arrays["plausible"])
        assert set(arrays["clause"]) <= set(CLAUSES)
        # Every trial's query point is a point of its scene's cloud.
        cloud = arrays["scene_xyz"][arrays["trial_scene"], arrays["trial_point"]]
        np.testing.assert_allclose(cloud[:, 2], arrays["trial_xyz"][:, 2])
        # Raw outcomes are there to recompute labels without re-simulating.
        assert arrays["final_position"].shape == (4, 3) and arrays["support"].dtype.kind == "U"
    acting = [str(a["acting"][0]) for a in shards]
    assert acting == [acting_item_for(TINY, i) for i in range(4)]
    assert not set(acting) & {"choco_pie_box", "cleanser_bottle"}


def test_acting_items_are_sampled_evenly():
    config = DatasetConfig(scenes=140)
    counts = {name: 0 for name in config.pool}
    for i in range(140):
        counts[acting_item_for(config, i)] += 1
    assert set(counts.values()) == {10}


def test_same_seed_one_or_two_workers_identical_shards(one_worker, tmp_path):
    generate_dataset(TINY, tmp_path / "two", workers=2, progress=False)
    assert_same_shards(one_worker, tmp_path / "two")


def test_resume_after_a_kill_mid_run(one_worker, tmp_path):
    out = tmp_path / "killed"
    cmd = [
        str(BIN / "generate_data"),
        "--labels",
        "semantic",
        "--scenes",
        "4",
        "--trials",
        "4",
        "--shard-size",
        "1",
        "--points",
        "1500",
        "--item-points",
        "400",
        "--seed",
        "7",
        "--empty-fraction",
        "0.25",
        "--out",
        str(out),
        "--no-progress",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    try:
        while time.time() < deadline and not (out / shard_name(1)).exists():
            time.sleep(0.05)
        assert (out / shard_name(1)).exists(), "generation never wrote its second shard"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    # Whatever a kill left behind, nothing half-written passes for a shard.
    with pytest.raises(DatasetError, match="incomplete"):
        DatasetReader(out)
    partial = DatasetReader(out, require_complete=False)
    for index in partial.shard_indices:
        partial.load_shard(index)
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["complete"]
    assert_same_shards(one_worker, out)


def test_corrupt_foreign_and_mismatched_data_is_refused(one_worker, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(one_worker, out)
    path = out / shard_name(2)
    data = bytearray(path.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 64] = b"\x00" * 64
    path.write_bytes(bytes(data))
    reader = DatasetReader(out)
    with pytest.raises(DatasetError, match=r"shard_00002.*checksum"):
        reader.load_shard(2)
    path.write_bytes(b"not a zip file at all")
    with pytest.raises(DatasetError, match=r"shard_00002.*corrupt"):
        reader.load_shard(2, verify_checksum=False)
    shutil.copy(one_worker / shard_name(3), out / shard_name(1))  # a shard in the wrong place
    with pytest.raises(DatasetError, match="another dataset or shard"):
        reader.load_shard(1, verify_checksum=False)
    reader.load_shard(0)  # the intact ones still load
    # Resuming with other settings into the same folder is refused, not mixed.
    with pytest.raises(DatasetError, match="different config"):
        generate_dataset(DatasetConfig(**{**TINY.to_dict(), "trials_per_scene": 5}), out, progress=False)
    (out / "manifest.json").write_text("{ not json")
    with pytest.raises(DatasetError, match="malformed"):
        DatasetReader(out)


def test_generation_resumes_by_regenerating_broken_shards(one_worker, tmp_path):
    out = tmp_path / "repair"
    shutil.copytree(one_worker, out)
    (out / shard_name(0)).write_bytes(b"garbage")
    (out / ".shard_00003.npz.tmp123.npz").write_bytes(b"half")
    generate_dataset(TINY, out, progress=False)
    assert not list(out.glob(".shard_*"))
    assert_same_shards(one_worker, out)


def test_stats_cli_prints_counts_and_draws_png(one_worker, tmp_path):
    png = tmp_path / "stats.png"
    res = subprocess.run(
        [str(BIN / "dataset_stats"), str(one_worker), "--png", str(png), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    stats = json.loads(res.stdout[: res.stdout.rindex("}") + 1])
    assert stats["trials"] == 16 and sum(v["trials"] for v in stats["per_item"].values()) == 16
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = subprocess.run([str(BIN / "dataset_stats"), str(tmp_path)], capture_output=True, text=True)
    assert bad.returncode == 2 and "no manifest.json" in bad.stderr


def test_labels_can_be_recomputed_from_raw_outcomes(one_worker):
    from pack_sim.labels import relabel_shard

    for arrays in load_all(one_worker):
        again = relabel_shard(arrays, "semantic")
        for key in ("plausible", "clause", "label"):
            np.testing.assert_array_equal(again[key], arrays[key], err_msg=key)
        baseline = relabel_shard(arrays, "stability")
        np.testing.assert_array_equal(baseline["label"], arrays["stable"])


def test_variety_data_has_variants_order_prefixes_and_aimed_drops(tmp_path):
    from pack_sim.assets.catalogue import TRAINING_FAMILIES, family_of
    from pack_sim.assets.variants import TRAINING_VARIANTS
    from pack_sim.datagen.proposals import PROPOSAL_KINDS
    from pack_sim.datagen.stats import dataset_stats
    from pack_sim.labels import relabel_shard

    config = DatasetConfig(
        labels="semantic",
        scenes=6,
        trials_per_scene=8,
        shard_size=3,
        n_points=1500,
        m_points=400,
        seed=3,
        empty_fraction=0.2,
        pool=TRAINING_FAMILIES,
        variety=True,
        order_fraction=0.6,
        proposal_fraction=0.75,
    )
    assert "variety" in config.to_dict() and "variety" not in TINY.to_dict()  # old digests stay
    generate_dataset(config, tmp_path, workers=1, progress=False)
    kinds, aimed = set(), set()
    for arrays in load_all(tmp_path):
        for name in arrays["acting"]:
            family, _, k = str(name).partition("~")
            assert family in TRAINING_FAMILIES and int(k) in TRAINING_VARIANTS
        for text in arrays["scene_items"]:
            assert all(int(s["name"].partition("~")[2]) in TRAINING_VARIANTS for s in json.loads(text))
        kinds |= set(arrays["scene_kind"])
        aimed |= set(arrays["proposal"])
        again = relabel_shard(arrays, "semantic")  # supports and touching are stored: same verdicts
        np.testing.assert_array_equal(again["label"], arrays["label"])
    assert "order" in kinds and aimed <= set(PROPOSAL_KINDS) and len(aimed - {"uniform"}) >= 2
    stats = dataset_stats(DatasetReader(tmp_path))
    assert sum(v["trials"] for v in stats["proposals"].values()) == 48
    assert set(stats["clause_positives"]) <= set(CLAUSES)
    assert all(family_of(n) == n for n in stats["per_item"])  # variants counted per family


def test_order_prefixes_packed_by_a_model_are_its_own_boxes(tmp_path):
    """--order-packer: the checkpoint packs the order prefixes through the cell's placement loop;
    the dataset records which checkpoint (path and sha256), and a changed checkpoint is refused.
    pack_sim finds the packer through its entry point (it does not import pack_cell)."""
    from pack_cell.order_prefixes import ModelOrderPacker
    from pack_sim.datagen.order_packers import order_packer_class

    assert order_packer_class() is ModelOrderPacker
    tag = ModelOrderPacker.tag("developed")
    config = DatasetConfig(
        labels="semantic",
        scenes=2,
        trials_per_scene=2,
        shard_size=2,
        n_points=1500,
        m_points=400,
        seed=4,
        empty_fraction=0.0,
        order_fraction=1.0,
        order_packer=tag,
        order_model_share=1.0,
    )
    generate_dataset(config, tmp_path, workers=1, progress=False)
    (arrays,) = load_all(tmp_path)
    assert list(arrays["scene_kind"]) == ["order_model", "order_model"]
    assert all(json.loads(text) for text in arrays["scene_items"])  # the model put items in the box
    assert DatasetReader(tmp_path).config.order_packer == tag and len(tag.rpartition("#")[2]) == 16
    with pytest.raises(ValueError, match="has changed"):
        ModelOrderPacker(tag.rpartition("#")[0] + "#0000000000000000")
