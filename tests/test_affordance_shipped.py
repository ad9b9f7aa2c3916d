"""The checkpoints shipped with the package: they load, say what they are, and behave semantically."""

from __future__ import annotations

import numpy as np
import pytest

from pack_affordance.inference.predictor import AffordancePredictor
from pack_affordance.network.checkpoint import CheckpointError, load_checkpoint, shipped_checkpoint


@pytest.mark.parametrize(
    ("name", "features", "labels"), [("developed", "xyzrgb", "semantic"), ("baseline", "xyz", "stability")]
)
def test_shipped_checkpoints_load_and_describe_themselves(name, features, labels):
    model, info = load_checkpoint(shipped_checkpoint(name))
    assert model.config.features == features
    assert info["data"]["labels"] == labels and len(info["data"]["manifest_sha256"]) == 64
    assert {"f1", "ap", "precision", "recall"} <= set(info["validation"])
    assert shipped_checkpoint(name).stat().st_size < 8 * 2**20
    with pytest.raises(CheckpointError, match="no shipped checkpoint"):
        shipped_checkpoint("latest")


@pytest.fixture(scope="module")
def developed():
    return AffordancePredictor(shipped_checkpoint("developed"))


@pytest.mark.parametrize(
    ("seed", "hard", "soft", "acting"),
    [
        (101, "bleach_cleanser", "orange", "chips_can"),
        (102, "chips_can", "pudding_box", "bleach_cleanser"),
        (103, "sugar_box", "peach", "chips_can"),
    ],
)
def test_developed_model_puts_a_hard_item_by_the_hard_one(sim, developed, seed, hard, soft, acting):
    """A fresh scene (hard and soft item placed by the scene rules): the best point for a hard
    acting item is nearer the hard item than the soft one."""
    sim.reset(seed, [hard, soft], "semantic")
    states = {s["name"]: np.asarray(s["position"][:2]) for s in sim.item_states()}
    assert set(states) == {hard, soft}
    cloud = sim.observe(seed=seed).cloud
    item = sim.item_cloud(acting, 10000)
    heatmap = developed.predict(cloud.xyz, cloud.rgb, item.xyz, item.rgb, yaws=(0.0, np.pi / 2))
    best = heatmap.best_xyz[:2]
    d_hard, d_soft = np.linalg.norm(best - states[hard]), np.linalg.norm(best - states[soft])
    assert d_hard < d_soft, f"best {best} is {d_hard:.3f} m from {hard} but {d_soft:.3f} m from {soft}"
