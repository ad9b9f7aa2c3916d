"""The affordance node's ROS-free core: which (scene, item) pairs are scored, and what comes out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pack_affordance.inference.predictor import AffordancePredictor
from pack_affordance.inference.scoring import (
    PlacementScorer,
    ReceivedCloud,
    ScoringConfig,
    cloud_problem,
    pair_problem,
)
from pack_affordance.network.checkpoint import shipped_checkpoint
from pack_msgs_py.pointcloud2 import Cloud


def _received(
    n: int, frame: str = "box", stamp: float = 10.0, rgb: bool = True, invalid: int = 0
) -> ReceivedCloud:
    rng = np.random.default_rng(n)
    xyz = np.column_stack([rng.uniform(-0.19, 0.19, (n, 2)), np.zeros(n)]).astype(np.float32)
    colours = rng.integers(0, 256, (n, 3), dtype=np.uint8) if rgb else None
    return ReceivedCloud(Cloud(xyz, colours, frame_id=frame), n + invalid, stamp)


@pytest.mark.parametrize(
    ("cloud", "need_rgb", "reason"),
    [
        (_received(0), False, "scene cloud is empty"),
        (_received(500, frame="camera_link"), False, "in frame 'camera_link', expected 'box'"),
        (_received(400, invalid=600), False, "600 of 1000 points NaN or infinite"),
        (_received(100), False, "only 100 finite points"),
        (_received(500, rgb=False), True, "no rgb field"),
    ],
)
def test_bad_clouds_are_refused_with_the_reason(cloud: ReceivedCloud, need_rgb: bool, reason: str) -> None:
    problem = cloud_problem(cloud, "scene", "box", need_rgb, ScoringConfig())
    assert problem is not None and reason in problem


def test_a_few_invalid_points_and_a_missing_rgb_for_an_xyz_model_are_fine() -> None:
    assert cloud_problem(_received(900, invalid=100), "scene", "box", False, ScoringConfig()) is None
    assert cloud_problem(_received(900, rgb=False), "scene", "box", False, ScoringConfig()) is None
    assert cloud_problem(_received(900, frame="x"), "scene", "", False, ScoringConfig()) is None  # any frame


def test_an_item_older_than_the_scene_waits_unless_streams_are_allowed() -> None:
    scene, item = _received(900, stamp=20.0), _received(900, frame="item", stamp=19.5)
    assert "older than the scene" in (pair_problem(scene, item, ScoringConfig()) or "")
    assert pair_problem(scene, item, ScoringConfig(item_must_follow_scene=False)) is None
    assert pair_problem(scene, _received(900, frame="item", stamp=20.0), ScoringConfig()) is None


def test_config_rejects_nonsense() -> None:
    with pytest.raises(ValueError, match="yaws_deg"):
        ScoringConfig(yaws_deg=())
    with pytest.raises(ValueError, match="top_k"):
        ScoringConfig(top_k=0)
    for bad in (-0.01, float("nan"), 0.3):  # 0.3 m: past the middle of the 0.4 m box
        with pytest.raises(ValueError, match="wall_margin"):
            ScoringConfig(wall_margin=bad)


@pytest.fixture(scope="module")
def scorer() -> PlacementScorer:
    predictor = AffordancePredictor(shipped_checkpoint("developed"), threads=2)
    return PlacementScorer(
        predictor, ScoringConfig(top_k=4, scene_points=3000, item_points=1000), "developed"
    )


def test_scoring_a_pair_gives_ranked_distinct_candidates_with_the_input_stamps(
    scorer: PlacementScorer,
) -> None:
    scene, item = _received(5000, stamp=12.5), _received(2000, frame="item", stamp=13.0)
    assert scorer.problem(scene, item) is None
    scored = scorer.score(scene, item)
    p = scored.prediction
    assert (p.scene_stamp, p.item_stamp, p.frame_id, p.checkpoint) == (12.5, 13.0, "box", "developed")
    assert p.scene_points == 3000 and p.item_points == 1000 and len(scored.heatmap.xyz) == 3000
    scores = [c.score for c in p.candidates]
    assert scores == sorted(scores, reverse=True) and scores[0] == pytest.approx(scored.heatmap.best_score)
    xy = np.array([(c.x, c.y) for c in p.candidates])
    gaps = np.linalg.norm(xy[:, None] - xy[None], axis=2)[np.triu_indices(len(xy), 1)]
    assert (gaps >= 0.03 - 1e-6).all()
    assert {round(math.degrees(c.yaw)) for c in p.candidates} <= {0, 90}
    assert scored.scene_rgb is not None and scored.scene_rgb.shape == (3000, 3)
    again = scorer.score(scene, item).prediction
    assert [c.to_dict() for c in again.candidates] == [c.to_dict() for c in p.candidates]  # seeded
