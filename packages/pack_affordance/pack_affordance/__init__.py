"""Learned object-object affordance for placement: model, training, inference, packing, evaluation."""
