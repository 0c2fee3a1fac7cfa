"""Experiment runners over finished runs and models: ``compare`` (online runs against offline
models on one drive) and ``report`` (the paper's two tables on the synthetic world)."""
