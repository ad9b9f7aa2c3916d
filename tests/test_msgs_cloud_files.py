"""Cloud files on disk: round trip, validation errors that name the problem, atomic writes."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from pack_msgs_py.cloud_files import CloudFile, CloudFileError, load_cloud, save_cloud, save_ply


def cloud(n: int = 100) -> CloudFile:
    rng = np.random.default_rng(0)
    return CloudFile(
        rng.uniform(-0.2, 0.2, (n, 3)).astype(np.float32),
        rng.integers(0, 256, (n, 3), np.uint8),
        point_fields={"instance": np.array(["floor"] * n)},
        arrays={"T": np.eye(4)},
        meta={"seed": 3},
    )


def test_round_trip_keeps_everything(tmp_path):
    c = cloud()
    save_cloud(tmp_path / "c.npz", c)
    back = load_cloud(tmp_path / "c.npz")
    np.testing.assert_array_equal(back.xyz, c.xyz)
    np.testing.assert_array_equal(back.rgb, c.rgb)
    assert back.frame_id == "box" and back.meta == {"seed": 3}
    assert list(back.point_fields["instance"][:2]) == ["floor", "floor"]
    np.testing.assert_array_equal(back.arrays["T"], np.eye(4))


def test_written_files_have_the_usual_permissions_and_no_temporaries(tmp_path):
    save_cloud(tmp_path / "c.npz", cloud())
    save_ply(tmp_path / "c.ply", cloud().xyz, cloud().rgb)
    mask = os.umask(0)
    os.umask(mask)
    for name in ("c.npz", "c.ply"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o666 & ~mask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.npz", "c.ply"]


def test_ply_header_and_size(tmp_path):
    c = cloud(10)
    data = save_ply(tmp_path / "c.ply", c.xyz, c.rgb).read_bytes()
    header, body = data.split(b"end_header\n")
    assert b"element vertex 10" in header and len(body) == 10 * 15


@pytest.mark.parametrize(
    ("xyz", "rgb", "message"),
    [
        (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8), "empty"),
        (np.zeros((5, 2), np.float32), np.zeros((5, 3), np.uint8), "shape"),
        (np.full((5, 3), np.nan, np.float32), np.zeros((5, 3), np.uint8), "non-finite"),
        (np.zeros((5, 3), np.float32), np.zeros((4, 3), np.uint8), "does not match"),
        (np.zeros((5, 3), np.float32), np.full((5, 3), 2.0), "must be finite and in"),
    ],
)
def test_bad_clouds_are_refused_with_the_reason(tmp_path, xyz, rgb, message):
    with pytest.raises(CloudFileError, match=message):
        save_cloud(tmp_path / "bad.npz", CloudFile(xyz, rgb))
    assert not list(tmp_path.iterdir())


def test_corrupt_or_foreign_files_are_refused(tmp_path):
    with pytest.raises(CloudFileError, match="does not exist"):
        load_cloud(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(CloudFileError, match="not a readable"):
        load_cloud(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", points=np.zeros((3, 3)))
    with pytest.raises(CloudFileError, match="no 'xyz'"):
        load_cloud(tmp_path / "other.npz")
