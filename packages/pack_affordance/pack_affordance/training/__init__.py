"""Training: the training loop, trial data from generated datasets, augmentation, dense rule
targets, metrics and multi-process (torch.distributed) training."""
