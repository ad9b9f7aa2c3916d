"""The pack_sim command-line tools, run as the installed console scripts a user calls."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from pack_msgs_py.cloud_files import load_cloud

BIN = Path(sys.executable).parent


def run(tool: str, *args: str) -> subprocess.CompletedProcess:
    exe = shutil.which(tool, path=str(BIN))
    assert exe, f"{tool} is not installed next to {sys.executable}"
    return subprocess.run([exe, *args], capture_output=True, text=True, timeout=300)


@pytest.mark.render
def test_build_scene_writes_cloud_ply_and_png(tmp_path):
    out = tmp_path / "scene"
    res = run("build_scene", "--items", "sugar_box,apple,chips_can", "--points", "4000", "--out", str(out))
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["points"] == 4000
    assert [i["name"] for i in summary["items"]] == ["sugar_box", "apple", "chips_can"]
    assert summary["items"][0]["label"] == "hard stackable"
    assert set(summary["timings_s"]) >= {"scene_build_settle", "render_and_cloud"}
    cloud = load_cloud(out / "scene.npz")
    assert len(cloud) == 4000 and cloud.frame_id == "box"
    assert set(np.unique(cloud.point_fields["instance"])) >= {"floor", "apple#1"}
    assert cloud.arrays["box_from_optical"].shape == (4, 4)
    assert (out / "scene.ply").read_bytes().startswith(b"ply\nformat binary_little_endian")
    image = Image.open(out / "topview.png")
    assert image.format == "PNG" and image.size[0] > 600


def test_run_trial_prints_the_outcome(tmp_path):
    res = run("run_trial", "--items", "cracker_box", "--item", "sugar_box", "--x", "0.1", "--y", "0.1")
    assert res.returncode == 0, res.stderr
    result = json.loads(res.stdout)
    assert result["outcome"]["item"] == "sugar_box"
    assert isinstance(result["outcome"]["stable"], bool)
    assert len(result["scene"]["items"]) == 1


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--item", "durian", "--x", "0", "--y", "0"), "unknown item 'durian'"),
        (("--item", "apple", "--x", "0.5", "--y", "0"), "outside the box"),
        (("--items", "apple,durian", "--item", "apple", "--x", "0", "--y", "0"), "unknown item 'durian'"),
        (("--item", "apple", "--x", "0", "--y", "0", "--ycb-root", "/nonexistent/ycb"), "does not exist"),
    ],
)
def test_bad_input_is_one_clear_line_and_exit_2(args, message):
    res = run("run_trial", *args)
    assert res.returncode == 2
    assert message in res.stderr and "Traceback" not in res.stderr
