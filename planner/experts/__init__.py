"""Expert planners for training data and baselines: medial axis, EGO-style, Safe EGO, ViGO-style."""
