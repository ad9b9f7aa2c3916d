"""Ensembles (pack_affordance.network.ensemble): the mean of their members' logits wherever a network scores,
one checkpoint on disk, and clear errors for members that cannot score together."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from affordance_helpers import SMALL

from pack_affordance.inference.predictor import AffordancePredictor, dense_affordance
from pack_affordance.network.checkpoint import (
    CheckpointError,
    load_checkpoint,
    save_checkpoint,
    save_ensemble,
)
from pack_affordance.network.ensemble import EnsembleNet
from pack_affordance.network.model import AffordanceNet, ModelConfig
from pack_affordance.training.data import load_dataset
from pack_affordance.training.loop import evaluate

YAWS = (0.0, math.pi / 2)


def small_model(seed: int, **changes) -> AffordanceNet:
    torch.manual_seed(seed)
    return AffordanceNet(ModelConfig.from_dict({**SMALL.to_dict(), **changes})).eval()


def logit(p: np.ndarray) -> np.ndarray:
    p = np.clip(p.astype(np.float64), 1e-12, 1 - 1e-12)
    return np.log(p / (1 - p))


@pytest.fixture(scope="module")
def clouds(sim):
    sim.reset(11, ["sugar_box", "apple", "chips_can"], "semantic")
    cloud = sim.observe(seed=11, instances=False).cloud
    item = sim.item_cloud("peach", 2000)
    return cloud.xyz, cloud.rgb, item.xyz, item.rgb


@pytest.fixture(scope="module")
def members() -> list[AffordanceNet]:
    # different widths and scene reads: only the inputs must agree
    return [small_model(0), small_model(1, kernel_lattice=0.02), small_model(2, critic_hidden=16)]


def test_dense_scores_are_the_sigmoid_of_the_members_mean_logit(clouds, members):
    ensemble = EnsembleNet(members)
    alone = [dense_affordance(m, *clouds, YAWS, seed=4) for m in members]
    both = dense_affordance(ensemble, *clouds, YAWS, seed=4)
    for h in alone:  # the same inputs: one scene subset, one set of query points
        np.testing.assert_array_equal(h.query_index, both.query_index)
    mean = np.mean([logit(h.query_scores) for h in alone], 0)
    np.testing.assert_allclose(logit(both.query_scores), mean, atol=2e-4)
    # and not simply one member's scores
    assert min(np.abs(logit(h.query_scores) - mean).max() for h in alone) > 1e-3


def test_trial_scores_in_validation_are_the_members_mean_logit(tiny_dataset, members):
    data, _ = load_dataset(tiny_dataset, progress=False)
    scores = [evaluate(m, data, 4, seed=0)[1] for m in members]
    _, together, labels = evaluate(EnsembleNet(members), data, 4, seed=0)
    assert len(together) == len(labels) == len(data.label)
    np.testing.assert_allclose(logit(together), np.mean([logit(s) for s in scores], 0), atol=2e-4)


def test_an_ensemble_checkpoint_loads_and_predicts_as_its_members(tmp_path, clouds, members):
    paths = [save_checkpoint(tmp_path / f"m{i}.pt", m, {"run": i}) for i, m in enumerate(members[:2])]
    path = save_ensemble(tmp_path / "ensemble.pt", paths, {"note": "two seeds"})
    model, info = load_checkpoint(path)
    assert isinstance(model, EnsembleNet) and len(model.members) == 2
    assert info["note"] == "two seeds"
    assert [m["info"] for m in info["ensemble"]] == [{"run": 0}, {"run": 1}]
    assert all(len(m["sha256"]) == 64 for m in info["ensemble"])
    assert "data" not in info  # the members say nothing of their labels
    stability = {"data": {"labels": "stability", "relabelled": True, "manifest": "x"}}
    baselines = [save_checkpoint(tmp_path / f"b{i}.pt", m, stability) for i, m in enumerate(members[:2])]
    _, baseline_info = load_checkpoint(save_ensemble(tmp_path / "baselines.pt", baselines))
    assert baseline_info["data"] == {"labels": "stability", "relabelled": True}  # validated as trained
    predictor = AffordancePredictor(path, threads=2)
    first = predictor.predict(*clouds, YAWS, seed=2)
    again = predictor.predict(*clouds, YAWS, seed=2)  # the item's encodings from the cache
    assert predictor.item_cache_info()["hits"] == 1
    want = dense_affordance(EnsembleNet(members[:2]), *clouds, YAWS, seed=2)
    np.testing.assert_array_equal(first.scores, again.scores)
    np.testing.assert_allclose(first.scores, want.scores, atol=1e-6)


def test_members_that_cannot_score_together_are_refused(tmp_path, members):
    with pytest.raises(ValueError, match="at least two members"):
        EnsembleNet(members[:1])
    with pytest.raises(ValueError, match="member 1 has features 'xyz'"):
        EnsembleNet([members[0], small_model(3, features="xyz")])
    with pytest.raises(ValueError, match="member 1 has query_points 32"):
        EnsembleNet([members[0], small_model(3, query_points=32)])
    with pytest.raises(ValueError, match="factored"):
        EnsembleNet([members[0], small_model(3, factored=True)])
    a = save_checkpoint(tmp_path / "a.pt", members[0])
    b = save_checkpoint(tmp_path / "b.pt", small_model(4, item_points=128))
    with pytest.raises(CheckpointError, match="item_points"):
        save_ensemble(tmp_path / "bad.pt", [a, b])
    with pytest.raises(CheckpointError, match="at least two"):
        save_ensemble(tmp_path / "bad.pt", [a])
    pair = save_ensemble(tmp_path / "pair.pt", [a, save_checkpoint(tmp_path / "c.pt", members[1])])
    with pytest.raises(CheckpointError, match="ensemble already"):
        save_ensemble(tmp_path / "bad.pt", [pair, a])
    assert not (tmp_path / "bad.pt").exists()


def test_an_ensemble_checkpoint_with_a_damaged_member_names_it(tmp_path, members):
    a = save_checkpoint(tmp_path / "a.pt", members[0])
    b = save_checkpoint(tmp_path / "b.pt", members[1])
    path = save_ensemble(tmp_path / "pair.pt", [a, b])
    payload = torch.load(path, weights_only=True)
    name = next(k for k in payload["state_dict"] if k.startswith("members.1."))
    payload["state_dict"][name] = payload["state_dict"][name] * float("nan")
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match=r"member 1\).*NaN"):
        load_checkpoint(path)
    payload["state_dict"]["members.2.stray"] = torch.zeros(1)
    del payload["state_dict"][name]
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match=r"member 1\).*missing"):
        load_checkpoint(path)
