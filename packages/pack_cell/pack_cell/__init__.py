"""The packing cell's bring-up and orchestration: the placement loop (thesis algorithm 1), the
packer node, order reports, the evaluation suite, the venv bring-up and the launch file, all
configured by config/cell.yaml."""
