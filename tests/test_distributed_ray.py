"""Data generation on a real two-node Ray cluster (ray.cluster_utils.Cluster, loopback only): the
same shard bytes as the local path, a worker killed mid-run is retried, and a rerun resumes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

# Keep every Ray address on loopback: Ray otherwise swaps 127.0.0.1 for the machine's routable IP.
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

from pack_sim.datagen.dataset import shard_name
from pack_sim.datagen.generator import generate_dataset

ray = pytest.importorskip("ray")
from ray.cluster_utils import Cluster  # noqa: E402
from test_sim_datagen import TINY  # noqa: E402  the same tiny dataset as the local path's tests

from pack_sim.datagen.ray_engine import TASK_NAME, generate_dataset_ray  # noqa: E402

NODE = {"num_cpus": 1, "node_ip_address": "127.0.0.1", "object_store_memory": 80 * 1024**2}
BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def cluster():
    """Head plus one worker node, one CPU each, on 127.0.0.1."""
    c = Cluster(
        initialize_head=True,
        connect=False,
        head_node_args={**NODE, "include_dashboard": False},
    )
    c.add_node(**NODE)
    c.wait_for_nodes()
    ray.init(address=c.address, log_to_driver=False)  # the driver connects from the main thread
    try:
        yield c
    finally:
        if ray.is_initialized():
            ray.shutdown()
        c.shutdown()


@pytest.fixture(scope="module")
def local_data(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local") / "data"
    generate_dataset(TINY, out, workers=1, progress=False)
    return out


def shard_bytes(folder: Path) -> list[bytes]:
    return [(folder / shard_name(i)).read_bytes() for i in range(TINY.num_shards)]


def task_pids() -> list[int]:
    """Ray worker processes running a shard task right now (their title is ray::<task name>)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmd = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if cmd.startswith(f"ray::{TASK_NAME}".encode()):
                pids.append(int(entry.name))
    return pids


def test_two_node_cluster_writes_the_local_bytes_even_when_a_worker_is_killed(cluster, local_data, tmp_path):
    out = tmp_path / "ray"
    result: dict = {}

    def run() -> None:
        try:
            result["manifest"] = generate_dataset_ray(TINY, out, address=cluster.address, progress=False)
        except BaseException as exc:  # noqa: BLE001 - reported by the main thread
            result["error"] = exc

    driver = threading.Thread(target=run)
    driver.start()
    killed = None
    deadline = time.time() + 120
    while killed is None and time.time() < deadline and driver.is_alive():
        pids = task_pids()
        if pids:
            time.sleep(1.0)  # let it get into the simulation
            killed = pids[0]
            os.kill(killed, signal.SIGKILL)
        time.sleep(0.1)
    driver.join(timeout=300)
    assert not driver.is_alive(), "the Ray run did not finish"
    assert "error" not in result, result.get("error")
    assert killed is not None, "no shard task was ever seen running"
    assert result["manifest"].to_dict()["complete"]
    assert shard_bytes(out) == shard_bytes(local_data)
    assert not list(out.glob(".shard_*"))
    local = json.loads((local_data / "manifest.json").read_text())["shards"]
    assert json.loads((out / "manifest.json").read_text())["shards"] == local


def test_rerunning_the_command_resumes_without_redoing_shards(cluster, local_data, tmp_path):
    out = tmp_path / "resume"
    out.mkdir()
    # A finished shard from an earlier run, plus a half-written temporary that must not be adopted.
    for i in (0, 2):
        (out / shard_name(i)).write_bytes((local_data / shard_name(i)).read_bytes())
    (out / f".{shard_name(1)}.partial.npz").write_bytes(b"half a shard")
    cmd = [str(BIN / "generate_data"), "--labels", "semantic", "--scenes", "4", "--trials", "4"]
    cmd += ["--shard-size", "1", "--points", "1500", "--item-points", "400", "--seed", "7"]
    cmd += ["--empty-fraction", "0.25", "--engine", "ray", "--address", cluster.address, "--out", str(out)]
    cmd += ["--no-progress"]
    env = {**os.environ, "RAY_ADDRESS": cluster.address}
    first = {i: (out / shard_name(i)).stat().st_mtime_ns for i in (0, 2)}
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["complete"]
    assert {i: (out / shard_name(i)).stat().st_mtime_ns for i in (0, 2)} == first  # adopted, not redone
    assert shard_bytes(out) == shard_bytes(local_data)
    stamps = [(out / shard_name(i)).stat().st_mtime_ns for i in range(TINY.num_shards)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stderr
    assert [(out / shard_name(i)).stat().st_mtime_ns for i in range(TINY.num_shards)] == stamps


def test_the_nodes_and_the_default_paths_never_import_ray():
    code = (
        "import sys\n"
        "import pack_affordance.affordance_node, pack_sim.sim_node, pack_cell.packer_node\n"
        "import pack_sim.cli.generate_data, pack_sim.datagen.generator, pack_cell.evaluation.cli\n"
        "off = ('ray', 'pack_sim.datagen.ray_engine', 'pack_affordance.training.distributed')\n"
        "bad = [m for m in sys.modules if m in off or m.startswith('ray.')]\n"
        "assert not bad, bad\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr


def test_evaluation_placements_on_the_cluster_equal_the_local_ones(cluster, tmp_path):
    """evaluate_affordance --engine ray: the rates scenes and a whole order as Ray tasks give the
    very rows of the local run (same checkpoints, seed and torch threads)."""
    from pack_affordance.network.checkpoint import resolve_checkpoint
    from pack_cell.evaluation.fanout import EvalSetup, RayRunner, build
    from pack_cell.evaluation.orders import order_run
    from pack_cell.evaluation.rates import rate_scene
    from pack_msgs_py.box import BoxSpec

    setup = EvalSetup(
        developed=str(resolve_checkpoint("developed")),
        baseline=str(resolve_checkpoint("baseline")),
        box=BoxSpec(),
        catalogue="",
        seed=0,
        quick=True,
        retries=1,
        threads=1,
    )
    ev, placers, order_placers = build(setup, tmp_path)
    local = [rate_scene(ev, placers, "held_out", i) for i in range(3)]
    order = ["sugar_box", "apple", "chips_can"]
    local_order = order_run(ev, order_placers["developed+retries"], order, 0)
    runner = RayRunner(setup)  # joins the test cluster the fixture connected to
    try:
        assert list(runner.run_scenes("held_out", [0, 1, 2], list(placers))) == local
        assert list(runner.run_orders("developed+retries", [(0, order)])) == [local_order]
    finally:
        runner.close()
    assert {row["item"] for row in local[0].values()} == {local[0]["developed"]["item"]}
