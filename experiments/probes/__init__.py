"""Probes of trained checkpoints (and the runners that write tables into docs/): run each as
``python -m experiments.probes.NAME ...`` from the repository root; what they share is in
``experiments.probes.common``."""
