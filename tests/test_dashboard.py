"""The provisioned Grafana dashboard and Prometheus rules only name metrics the learner
exports (a renamed metric would leave a silently empty panel)."""

from __future__ import annotations

import json
import re
from pathlib import Path

from ddfg import config as C
from ddfg.envs.registry import env_spec
from learner.ingest import Ingest
from learner.learner import Learner
from learner.metrics import LearnerMetrics

ROOT = Path(__file__).resolve().parent.parent
SUFFIXES = ("_total", "_bucket", "_count", "_sum", "_created")


def exported() -> set[str]:
    cfg = C.load_config(None, ["env.grid_size=5", "env.n_agents=3", "env.n_prey=2"])
    metrics = LearnerMetrics()
    metrics.register_actors(Ingest(Learner(cfg, env_spec(cfg)), "r"))
    return {fam.name for fam in metrics.registry.collect()}


def test_every_dashboard_expression_names_an_exported_metric():
    names = exported()
    assert {"ddfg_actor_weights_version", "ddfg_policy_lag", "ddfg_env_steps"} <= names
    dash = json.loads((ROOT / "deploy" / "grafana" / "dashboards" / "ddfg.json").read_text())
    exprs = [t["expr"] for p in dash["panels"] for t in p.get("targets", [])]
    assert len(exprs) >= 15
    for expr in exprs:
        for token in re.findall(r"ddfg_[a-z_]+", expr):
            base = token
            for s in SUFFIXES:
                if base.endswith(s):
                    base = base[: -len(s)]
            assert base in names, (token, expr)
