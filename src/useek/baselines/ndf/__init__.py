"""Neural Descriptor Fields baseline: model, occupancy training, pose optimisation."""
