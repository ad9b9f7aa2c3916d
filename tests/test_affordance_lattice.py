"""The kernel's lattice read (pack_affordance.network.lattice): what it computes, and that it is one function
whichever way it is indexed and whatever else is read with it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pack_affordance.network import lattice
from pack_affordance.network.lattice import lattice_read
from pack_affordance.network.point_kernels import lattice_layout
from pack_affordance.network.point_ops import three_nn_interpolate


def centres_and_values(seed: int, n: int = 200, channels: int = 5) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    xyz = torch.rand(1, n, 3, generator=g) * torch.tensor([0.4, 0.4, 0.15]) - torch.tensor([0.2, 0.2, 0.0])
    return xyz, torch.randn(1, n, channels, generator=g)


def positions(seed: int, p: int = 300) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(1, p, 3, generator=g) * torch.tensor([0.5, 0.5, 0.3]) - torch.tensor([0.25, 0.25, 0.0])


def test_weights_are_convex_and_a_node_reads_what_o2o_reads_there():
    """Every position blends 8 corners with weights summing to one, each corner 3 centres likewise;
    a position on a lattice node reads exactly the three-nearest interpolation at that node."""
    centres, values = centres_and_values(0)
    spacing = 0.02
    pos = positions(1)
    read = lattice_read(pos, centres, spacing)
    assert torch.allclose(read.corner_w.sum(-1), torch.ones(1, 300), atol=1e-6)
    assert (read.corner_w >= 0).all() and (read.node_w >= 0).all()
    assert torch.allclose(read.node_w.sum(-1), torch.ones(len(read.node_w)), atol=1e-6)
    on_nodes = torch.tensor([[[0.04, -0.06, 0.02], [-0.1, 0.12, 0.08], [0.0, 0.0, 0.0]]])
    got = lattice_read(on_nodes, centres, spacing).read(values)
    want = three_nn_interpolate(on_nodes, centres, values)
    assert torch.allclose(got, want, atol=1e-5)


def test_a_fine_lattice_approaches_the_exact_read():
    """Halving the spacing brings the read closer to O2O's read at every position."""
    centres, values = centres_and_values(2)
    pos = positions(3)
    exact = three_nn_interpolate(pos, centres, values)
    errors = [(lattice_read(pos, centres, s).read(values) - exact).abs().mean().item() for s in (0.04, 0.01)]
    assert errors[1] < 0.5 * errors[0]


def test_the_read_does_not_depend_on_what_else_is_read_or_how_nodes_are_indexed(monkeypatch):
    """Positions read alone, among others, in a batch with another scene, or through the compact
    (occupied nodes only) table of a large block: the same values."""
    (ca, va), (cb, vb) = centres_and_values(4), centres_and_values(5)
    pa, pb = positions(6), positions(7)
    alone = lattice_read(pa, ca, 0.02).read(va)
    among = lattice_read(torch.cat([pa, pb], 1), ca, 0.02).read(va)[:, :300]
    batch = lattice_read(torch.cat([pa, pb]), torch.cat([ca, cb]), 0.02).read(torch.cat([va, vb]))
    monkeypatch.setattr(lattice, "DENSE_NODES", 0)
    compact = lattice_read(pa, ca, 0.02)
    assert compact.table_rows == len(compact.node_rows)
    for other in (among, batch[:1], compact.read(va)):
        assert torch.allclose(alone, other, atol=1e-6)
    assert torch.allclose(batch[1:], lattice_read(pb, cb, 0.02).read(vb), atol=1e-6)


def test_gradients_reach_the_centre_values():
    """Training backpropagates through the read into the scene features (not into positions)."""
    centres, values = centres_and_values(8)
    values.requires_grad_(True)
    read = lattice_read(positions(9), centres, 0.02)
    read.read(values).sum().backward()
    assert values.grad is not None and values.grad.abs().sum() > 0
    # Each position's weights sum to one, so the total gradient is the number of positions read.
    assert np.isclose(values.grad.sum().item() / values.shape[-1], 300, rtol=1e-4)


def test_spacing_must_be_positive():
    centres, _ = centres_and_values(0)
    with pytest.raises(ValueError, match="spacing must be positive"):
        lattice_read(positions(0), centres, 0.0)


def test_the_read_is_not_a_weight():
    """with_kernel_lattice keeps every weight; back at spacing 0 the network is the exact one again."""
    from pack_affordance.network.model import AffordanceNet, ModelConfig, with_kernel_lattice

    torch.manual_seed(0)
    exact = AffordanceNet(ModelConfig()).eval()
    lat = with_kernel_lattice(exact, 0.02)
    assert lat.config.kernel_lattice == 0.02 and not lat.training
    back = with_kernel_lattice(lat, 0.0)
    for a, b, c in zip(exact.state_dict().values(), lat.state_dict().values(), back.state_dict().values()):
        assert torch.equal(a, b) and torch.equal(a, c)
    assert back.config == exact.config


@pytest.mark.parametrize("dense_nodes", [lattice.DENSE_NODES, 0])  # the dense table, the compact one
def test_the_compiled_layout_is_the_torch_layout_bit_for_bit(monkeypatch, dense_nodes):
    """CPU float32 reads take point_kernels' loop, other devices the torch code: one layout."""
    monkeypatch.setattr(lattice, "DENSE_NODES", dense_nodes)
    pos = torch.cat([positions(7), positions(8) + 0.013])  # a batch of two scenes
    pos[0, :3] = torch.tensor([[0.04, -0.06, 0.02], [-0.1, 0.12, 0.08], [0.0, 0.0, 0.0]])  # on nodes
    compiled = lattice_layout(pos.numpy(), 0.02, dense_nodes)
    by_torch = lattice._layout_torch(pos, 0.02)
    assert by_torch[2].shape[0] < pos.shape[1] * 16  # nodes shared between positions
    for name, a, b in zip(("corners", "weights", "rows", "scene", "xyz", "table"), compiled, by_torch):
        assert np.array_equal(np.asarray(a), np.asarray(b)) and np.asarray(a).dtype == np.asarray(b).dtype, (
            name
        )
