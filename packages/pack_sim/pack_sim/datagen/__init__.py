"""Interaction data: the sharded dataset format, the generator that fills it from simulated
placement trials, and its statistics."""
