"""The network: PointNet++ backbones, the item-as-kernel head, semantic heads, ensembles and
checkpoints (what a trained model is and how it is saved and loaded)."""
