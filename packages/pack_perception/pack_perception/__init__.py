"""Real point clouds for the packing cell: bag replay, camera drivers, conditioning into the box frame."""
