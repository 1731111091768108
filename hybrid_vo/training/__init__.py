"""Training loop, checkpoints and distributed helpers shared by all networks."""
