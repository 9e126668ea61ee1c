"""DOLO ("Duckies Only Look Once"): the learned tracker's dataset, model and training."""
