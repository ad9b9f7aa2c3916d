"""Learned object-object affordance for placement: model, point ops, checkpoints, training,
inference, scoring and the affordance node. No SAPIEN, no perception, no cell orchestration."""
