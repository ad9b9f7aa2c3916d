"""Training with torch.distributed for real: two DDP ranks (gloo, started by torchrun on 127.0.0.1)
take the same optimisation steps as one process on the same global batches, and train_affordance
under torchrun writes its folder from rank 0 and resumes."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import torch
from affordance_helpers import SMALL as SMALL_CONFIG

from pack_affordance.network.model import AffordanceNet
from pack_affordance.training.data import VALIDATION_EVERY, load_dataset
from pack_affordance.training.distributed import rank_shards
from pack_affordance.training.loop import TrainConfig, train_epoch_parts
from pack_sim.datagen.dataset import Manifest

BIN = Path(sys.executable).parent
SMALL = json.loads(json.dumps(SMALL_CONFIG.to_dict()))  # JSON-able, for the rank script
CONFIG = TrainConfig(epochs=2, batch_scenes=4, seed=5, threads=1)
RANK_SCRIPT = textwrap.dedent(
    """
    import json, sys
    from pathlib import Path
    import torch
    from pack_affordance.training import distributed as dm
    from pack_affordance.network.model import AffordanceNet, ModelConfig
    from pack_affordance.training.loop import TrainConfig, train_epoch_parts
    from pack_affordance.training.data import VALIDATION_EVERY, load_dataset
    from pack_sim.datagen.dataset import Manifest
    from torch.nn.parallel import DistributedDataParallel

    dataset, model_json, train_json, out = sys.argv[1:5]
    dist = dm.from_environment()
    dm.init_process_group(dist, "cpu")
    config = TrainConfig.from_dict(json.loads(train_json))
    torch.set_num_threads(1)
    shards = sorted(Manifest.load(Path(dataset)).shards)
    shards = [s for s in shards if s % VALIDATION_EVERY != VALIDATION_EVERY - 1]
    data, _ = load_dataset(dataset, dm.rank_shards(shards, dist.world, dist.rank), progress=False)
    counts = dm.all_gather_int(data.num_scenes, dist, "cpu")
    model_config = ModelConfig.from_dict(json.loads(model_json))
    torch.manual_seed(config.seed)
    model = AffordanceNet(model_config)
    net = DistributedDataParallel(model)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    for epoch in range(config.epochs):
        parts = {dist.rank: data}
        train_epoch_parts(net, opt, parts, counts, model_config, config, epoch, 2.0, False, ddp=True)
    if dist.is_main:
        torch.save(model.state_dict(), out)
    dm.barrier()  # leave together: a rank tearing gloo down while the other still saves can abort
    dm.destroy_process_group()
    """
)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def torchrun(*args: str, nproc: int = 2, timeout: int = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "GLOO_SOCKET_IFNAME": "lo", "OMP_NUM_THREADS": "1"}
    cmd = [str(BIN / "torchrun"), "--nnodes", "1", "--nproc-per-node", str(nproc)]
    cmd += ["--master-addr", "127.0.0.1", "--master-port", str(free_port()), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def test_two_ranks_take_the_steps_of_one_process_on_the_same_global_batches(tiny_dataset, tmp_path):
    script = tmp_path / "rank.py"
    script.write_text(RANK_SCRIPT)
    out = tmp_path / "ddp.pt"
    model_json, train_json = json.dumps(SMALL), json.dumps(CONFIG.to_dict())
    res = torchrun(str(script), str(tiny_dataset), model_json, train_json, str(out))
    assert res.returncode == 0, res.stderr[-3000:]
    ddp_state = torch.load(out)

    # One process, both ranks' parts of every global batch, gradients accumulated.
    shards = [
        s
        for s in sorted(Manifest.load(Path(tiny_dataset)).shards)
        if s % VALIDATION_EVERY != VALIDATION_EVERY - 1
    ]
    parts = {r: load_dataset(tiny_dataset, rank_shards(shards, 2, r), progress=False)[0] for r in range(2)}
    model_config = SMALL_CONFIG
    torch.set_num_threads(1)
    torch.manual_seed(CONFIG.seed)
    model = AffordanceNet(model_config)
    start = {k: v.clone() for k, v in model.state_dict().items()}
    opt = torch.optim.Adam(model.parameters(), lr=CONFIG.lr, weight_decay=CONFIG.weight_decay)
    counts = [p.num_scenes for p in parts.values()]
    for epoch in range(CONFIG.epochs):
        train_epoch_parts(model, opt, parts, counts, model_config, CONFIG, epoch, 2.0, False, ddp=False)
    one = model.state_dict()
    moved = False
    for name, param in model.named_parameters():
        np.testing.assert_allclose(
            ddp_state[name].numpy(), param.detach().numpy(), rtol=1e-4, atol=1e-5, err_msg=name
        )
        moved |= not torch.equal(start[name], one[name])
    assert moved, "the steps changed no parameter"


def test_train_affordance_under_torchrun_writes_from_rank_0_and_resumes(tiny_dataset, tmp_path):
    cfg = tmp_path / "small.yaml"
    cfg.write_text(json.dumps({"model": SMALL, "train": {"epochs": 1, "batch_scenes": 4, "threads": 1}}))
    out = tmp_path / "ddp"
    args = ["-m", "pack_affordance.cli.train", str(tiny_dataset), "--config", str(cfg), "--out", str(out)]
    res = torchrun(*args, "--quiet")
    assert res.returncode == 0, res.stderr[-3000:]
    summary = json.loads(res.stdout[res.stdout.index("{") :])  # rank 0 alone prints it
    assert res.stdout.count('"best_epoch"') == 1 and summary["best_epoch"] == 1
    assert {p.name for p in out.iterdir()} >= {"best.pt", "last.pt", "log.csv", "summary.json"}
    res = torchrun(*args, "--quiet", "--epochs", "2", "--resume")
    assert res.returncode == 0, res.stderr[-3000:]
    rows = (out / "log.csv").read_text().strip().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["1", "2"]
    info = torch.load(out / "last.pt", weights_only=False)
    assert info["epoch"] == 1
    # A spent budget: every rank stops before epoch 3 together (rank 0's clock decides), no hang.
    res = torchrun(*args, "--quiet", "--epochs", "4", "--resume", "--budget-minutes", "0")
    assert res.returncode == 0, res.stderr[-3000:]
    assert json.loads(res.stdout[res.stdout.index("{") :])["stopped_by_budget"]
    assert len((out / "log.csv").read_text().strip().splitlines()) == 3
