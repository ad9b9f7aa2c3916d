"""Box-frame detection from the floor plane and the wall tops, on real simulator captures."""

from __future__ import annotations

import numpy as np
import pytest

from pack_msgs_py.box import BoxSpec
from pack_perception.box_detection import detect_box_frame, min_area_rectangle, pose_parameters
from pack_perception.conditioning import ConditioningError, pose_matrix
from pack_perception.sim_recording import SensorNoise, sensor_cloud


@pytest.fixture(scope="module")
def wide_capture():
    """A capture whose view holds all four wall tops (a wider lens than the default camera)."""
    from pack_sim.camera import CameraConfig
    from pack_sim.packing_sim import PackingSim

    sim = PackingSim(camera=CameraConfig(width=320, height=240, fx=210.0, fy=210.0), n_points=1000)
    sim.reset(seed=2, items=["chips_can", "orange", "bleach_cleanser"])
    return sim.observe().frame


def _error_up_to_symmetry(found: np.ndarray, truth: np.ndarray, xyz: np.ndarray) -> float:
    """Largest point displacement between two box frames, over the square box's 4 rotations."""
    a = xyz @ found[:3, :3].T + found[:3, 3]
    b = xyz @ truth[:3, :3].T + truth[:3, 3]
    errors = []
    for k in range(4):
        c, s = np.cos(k * np.pi / 2), np.sin(k * np.pi / 2)
        errors.append(np.abs(a @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) - b).max())
    return float(min(errors))


@pytest.mark.parametrize(("position", "rpy"), [((0, 0, 0), (0, 0, 0)), ((0.03, -0.02, 0.01), (5, -4, 30))])
def test_detection_recovers_the_box_frame_of_a_tilted_turned_camera(wide_capture, position, rpy) -> None:
    xyz, _ = sensor_cloud(wide_capture, SensorNoise(), np.random.default_rng(0))
    moved = pose_matrix(position, rpy)  # the same view from a camera moved by this transform
    xyz = xyz @ moved[:3, :3].T + moved[:3, 3]
    truth = wide_capture.box_from_optical @ np.linalg.inv(moved)
    found = detect_box_frame(xyz, BoxSpec())
    assert np.allclose(found.rim_size, 0.41, atol=0.005)
    assert _error_up_to_symmetry(found.box_from_sensor, truth, xyz[::20]) < 0.006
    position_out, rpy_out = pose_parameters(found.box_from_sensor)
    np.testing.assert_allclose(pose_matrix(position_out, rpy_out), found.box_from_sensor, atol=1e-3)


def test_a_box_of_the_wrong_size_or_out_of_view_is_reported(wide_capture) -> None:
    xyz, _ = sensor_cloud(wide_capture, SensorNoise(), np.random.default_rng(1))
    with pytest.raises(ConditioningError, match="not the configured box's 0.610 x 0.610 m"):
        detect_box_frame(xyz, BoxSpec(0.6, 0.6, 0.3))
    with pytest.raises(ConditioningError, match="no wall tops found"):
        detect_box_frame(xyz, BoxSpec(0.4, 0.4, 0.5))
    half = xyz[xyz[:, 0] < 0.0]  # only half the box in view
    with pytest.raises(ConditioningError, match="whole box in view"):
        detect_box_frame(half, BoxSpec())


def test_min_area_rectangle_of_a_turned_rectangle() -> None:
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 1, 400)
    side = rng.integers(0, 4, 400)
    corners = np.array([[0, 0], [0.3, 0], [0.3, 0.2], [0, 0.2], [0, 0]])
    pts = corners[side] + (corners[side + 1] - corners[side]) * t[:, None]
    a = np.radians(20)
    pts = pts @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]]) + [1.0, 2.0]
    centre, angle, size = min_area_rectangle(pts)
    assert sorted(np.round(size, 4)) == [0.2, 0.3]
    assert np.isclose(np.mod(angle, np.pi / 2), np.mod(a, np.pi / 2), atol=1e-6)
    np.testing.assert_allclose(centre, pts.mean(axis=0), atol=0.01)
