"""The research notebook: experiment arms, checkpoint probes, tools and results.

Not installed (pyproject's packages.find does not name it); run its modules from the
repository root, e.g. ``python -m experiments.probes.graph_ablation CKPT``. It may import
the whole product; nothing in the product imports it (tests/test_layers.py).
"""
