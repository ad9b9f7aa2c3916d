"""Every package is a valid ament_python package: colcon builds it into the tree `ros2 run` resolves."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ["pack_msgs_py", "pack_sim", "pack_perception", "pack_affordance", "pack_cell"]
EXECUTABLES = {
    "pack_msgs_py": ["pack_topic"],
    "pack_sim": ["build_scene", "run_trial", "generate_data", "dataset_stats", "sim_node"],
    "pack_perception": ["camera_node", "record_sim_bag"],
    "pack_affordance": [
        "train_affordance",
        "predict_affordance",
        "validate_affordance",
        "affordance_node",
    ],
    "pack_cell": ["packer_node", "pack_cell", "pack_order", "evaluate_affordance"],
}


@pytest.mark.parametrize("pkg", PACKAGES)
def test_package_layout_follows_ament_python(pkg):
    d = ROOT / "packages" / pkg
    manifest = ET.parse(d / "package.xml").getroot()
    assert manifest.get("format") == "3"
    assert manifest.findtext("name") == pkg
    for tag in ("version", "description", "maintainer", "license"):
        assert manifest.findtext(tag), tag
    assert manifest.find("export/build_type").text == "ament_python"
    assert (d / "resource" / pkg).is_file()
    assert (d / pkg / "__init__.py").is_file()
    cfg = (d / "setup.cfg").read_text()
    assert f"script_dir=$base/lib/{pkg}" in cfg and f"install_scripts=$base/lib/{pkg}" in cfg


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory) -> Path:
    colcon = shutil.which("colcon", path=str(Path(sys.executable).parent))
    assert colcon, "colcon is not installed in the venv (scripts/setup.sh installs it)"
    work = tmp_path_factory.mktemp("colcon")
    res = subprocess.run(
        [
            colcon,
            "--log-base",
            str(work / "log"),
            "build",
            "--base-paths",
            str(ROOT / "packages"),
            "--build-base",
            str(work / "build"),
            "--install-base",
            str(work / "install"),
            # pack_interfaces (ament_cmake) against the PyPI wheels: their include-folder fix-up
            "--cmake-args",
            f"-DCMAKE_PROJECT_INCLUDE={ROOT / 'scripts/interfaces/wheel_prefix_fixes.cmake'}",
            f"-DPython3_EXECUTABLE={sys.executable}",
            "-DBUILD_TESTING=OFF",
        ],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "AMENT_PREFIX_PATH": str(Path(sys.executable).parents[1])},
    )
    assert res.returncode == 0, res.stdout + res.stderr
    return work / "install"


def test_colcon_install_tree_has_ament_index_and_executables(colcon_install):
    for pkg in PACKAGES:
        prefix = colcon_install / pkg
        assert (prefix / "share/ament_index/resource_index/packages" / pkg).is_file()
        assert (prefix / "share" / pkg / "package.xml").is_file()
        for exe in EXECUTABLES.get(pkg, []):
            path = prefix / "lib" / pkg / exe
            assert path.is_file() and os.access(path, os.X_OK), path


def test_install_tree_carries_the_shipped_checkpoints(colcon_install):
    share = colcon_install / "pack_affordance/share/pack_affordance/checkpoints"
    site = next((colcon_install / "pack_affordance/lib").glob("python3*/site-packages/pack_affordance"))
    for name in ("developed.pt", "baseline.pt", "MODEL_CARD.md"):
        assert (share / name).is_file() and (site / "checkpoints" / name).is_file(), name


def test_executable_resolves_and_runs_like_ros2_run(colcon_install, monkeypatch):
    """Like `ros2 run pack_sim run_trial`: prefix from the ament index, then <prefix>/lib/pack_sim/<exe>."""
    from ament_index_python.packages import get_package_prefix

    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join(str(colcon_install / p) for p in PACKAGES))
    prefix = Path(get_package_prefix("pack_sim"))
    assert prefix == colcon_install / "pack_sim"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        str(p) for pkg in PACKAGES for p in (colcon_install / pkg / "lib").glob("python3*/site-packages")
    )
    res = subprocess.run(
        [
            str(prefix / "lib" / "pack_sim" / "run_trial"),
            "--item",
            "plum",
            "--x",
            "0.05",
            "--y",
            "0.05",
            "--items",
            "sugar_box",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        cwd=colcon_install,
    )
    assert res.returncode == 0, res.stderr
    assert '"item": "plum"' in res.stdout
    # The code that ran is the installed copy, not the source tree.
    probe = subprocess.run(
        [sys.executable, "-c", "import pack_sim; print(pack_sim.__file__)"],
        env=env,
        capture_output=True,
        text=True,
        cwd=colcon_install,
    )
    assert str(colcon_install) in probe.stdout


def test_pip_install_provides_the_same_console_scripts():
    bindir = Path(sys.executable).parent
    for pkg, exes in EXECUTABLES.items():
        for exe in exes:
            assert (bindir / exe).is_file(), f"{exe} of {pkg} is not a console script in {bindir}"


def test_install_tree_carries_the_launch_file(colcon_install):
    share = colcon_install / "pack_cell/share/pack_cell"
    assert (share / "launch/pack_cell.launch.py").is_file()
    assert (share / "config/cell.yaml").is_file()


def test_installed_node_starts_like_ros2_run_and_rejects_a_bad_order(colcon_install, monkeypatch):
    """`ros2 run pack_cell packer_node` with an unknown item: one clear line, exit status 1."""
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join(str(colcon_install / p) for p in PACKAGES))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        str(p) for pkg in PACKAGES for p in (colcon_install / pkg / "lib").glob("python3*/site-packages")
    )
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    exe = colcon_install / "pack_cell/lib/pack_cell/packer_node"
    res = subprocess.run(
        [str(exe), "--ros-args", "-p", "order:=[apple, durian]"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        cwd=colcon_install,
    )
    assert res.returncode == 1, res.stdout + res.stderr
    assert "durian" in res.stderr and "Traceback" not in res.stderr


def test_interface_package_is_a_plain_rosidl_package():
    """pack_interfaces builds in an ordinary Jazzy workspace: nothing of the wheel fix-up in it."""
    d = ROOT / "packages" / "pack_interfaces"
    manifest = ET.parse(d / "package.xml").getroot()
    assert manifest.findtext("name") == "pack_interfaces"
    assert manifest.find("export/build_type").text == "ament_cmake"
    assert manifest.findtext("member_of_group") == "rosidl_interface_packages"
    cmake = (d / "CMakeLists.txt").read_text()
    listed = {line.strip().strip('"') for line in cmake.splitlines() if line.strip().startswith('"')}
    files = {str(p.relative_to(d)) for p in d.glob("*/*") if p.suffix in (".msg", ".srv", ".action")}
    assert listed == files, "CMakeLists.txt and the interface files disagree"
    assert "CMAKE_PROJECT_INCLUDE" not in cmake


def test_colcon_install_tree_has_the_typed_interfaces(colcon_install):
    prefix = colcon_install / "pack_interfaces"
    assert (prefix / "share/ament_index/resource_index/packages/pack_interfaces").is_file()
    for name in ("msg/PackedItem.msg", "srv/Place.srv", "action/PackOrder.action"):
        assert (prefix / "share/pack_interfaces" / name).is_file(), name
    site = next((prefix / "lib").glob("python3*/site-packages"))
    env = {**os.environ, "PYTHONPATH": str(site), "LD_LIBRARY_PATH": str(prefix / "lib")}
    probe = subprocess.run(
        [
            sys.executable,
            "-c",
            "import pack_interfaces.action as a; print(a.__file__); print(a.PackOrder.Goal().retries)",
        ],
        env=env,
        capture_output=True,
        text=True,
        cwd=colcon_install,
    )
    assert probe.returncode == 0, probe.stderr
    path, retries = probe.stdout.split()
    assert path.startswith(str(prefix)) and retries == "-1"
