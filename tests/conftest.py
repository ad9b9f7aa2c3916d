"""Shared fixtures: an isolated asset cache, one rendering PackingSim per session, fresh worlds."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator

import pytest

# Generated item assets go to a per-session folder, so tests never depend on a user's cache
# (subprocesses started by the tests inherit it).
os.environ.setdefault("PACK_SIM_ASSET_DIR", tempfile.mkdtemp(prefix="pack_sim_assets_"))


@pytest.fixture(scope="session")
def sim():
    """A PackingSim with its camera; the renderer's first frame costs seconds, so it is shared."""
    from pack_sim.packing_sim import PackingSim

    return PackingSim(n_points=10000)


@pytest.fixture
def world() -> Iterator:
    """An empty packing world (physics; renderer unused)."""
    from pack_sim.world import PackingWorld

    yield PackingWorld()


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """Ten one-scene shards (the tenth is the held-out split) of real simulated trials."""
    from pack_sim.datagen.dataset import DatasetConfig
    from pack_sim.datagen.generator import generate_dataset

    out = tmp_path_factory.mktemp("affordance_data") / "semantic"
    config = DatasetConfig(
        labels="semantic", scenes=10, trials_per_scene=8, shard_size=1, n_points=2048, m_points=1024, seed=3
    )
    generate_dataset(config, out, workers=1, progress=False)
    return out
