"""Every wait of the packer names the node it waits for (issue 37): the prediction wait starts once
the simulator has presented the item, so a slow presentation never counts against the affordance
node, and a missing affordance node or simulator is named in the item's error and the log."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from cell_helpers import Cell, Listener

pytestmark = pytest.mark.dds
pytest_plugins = ("cell_helpers",)  # the cell, cell_env and listener fixtures


def test_the_slow_or_missing_node_is_named(cell: Cell, listener: Listener, tmp_path: Path) -> None:
    sim = cell.start("pack_sim.sim_node")
    packer = cell.start(  # no affordance node at all
        "pack_cell.packer_node",
        report_dir=str(tmp_path / "reports"),
        verify=False,
        prediction_timeout_s=2.0,
        prediction_attempts=1,
    )
    assert listener.spin_until(lambda: "ready" in cell.log(packer), 120.0), cell.log(packer)
    result, _ = listener.order(["apple"], "no_affordance").result(120.0)
    (item,) = result.items
    assert not item.placed and item.error == "no prediction from affordance_node after 1 attempt(s)", (
        item.error
    )
    log = cell.log(packer)
    assert "no prediction for apple from affordance_node within 2 s" in log, log
    assert "sim_node presented the item in" in log, log  # the presentation was not the wait's

    assert sim.stop() == 0
    result, _ = listener.order(["apple"], "no_sim").result(120.0)
    assert not result.completed
    assert "is sim_node running?" in result.error or all(
        "is sim_node running?" in i.error for i in result.items
    ), result
