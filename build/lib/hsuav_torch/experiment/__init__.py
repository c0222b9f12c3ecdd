"""The experiment layer: Hydra app, provenance, TensorBoard logging and figures."""
