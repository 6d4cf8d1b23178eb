"""The ingest path's per-actor bookkeeping as Prometheus reads it."""

from __future__ import annotations

from prometheus_client import generate_latest

from ddfg import config as C
from ddfg.envs.registry import env_spec
from learner.ingest import Ingest
from learner.learner import Learner
from learner.metrics import LearnerMetrics
from protocol import EpisodeSpec, encode
from protocol.testing import random_episode


def test_per_actor_episodes_and_weight_versions_are_exported():
    cfg = C.load_config(
        None,
        [
            "env.grid_size=5",
            "env.n_agents=3",
            "env.n_prey=2",
            "env.max_steps=10",
            "algo.n_factors=2",
            "run.id=ing",
        ],
    )
    lr = Learner(cfg, env_spec(cfg))
    metrics = LearnerMetrics()
    ingest = Ingest(lr, "ing", metrics=metrics)
    metrics.register_actors(ingest)
    spec = EpisodeSpec.of(lr.spec, lr.algo.n_factors)
    # actor 0 goes through versions 0, 0, 3, 5; actor 1 never leaves version 0
    for seq, v in enumerate([0, 0, 3, 5]):
        assert ingest.accept(
            encode(
                random_episode(spec, 6, rng=seq, run="ing", actor_id=0, seq=seq, weights_version=v)
            )
        )
    assert ingest.accept(encode(random_episode(spec, 6, rng=9, run="ing", actor_id=1)))
    text = generate_latest(metrics.registry).decode()
    for line in (
        'ddfg_actor_episodes_total{actor="0"} 4.0',
        'ddfg_actor_episodes_total{actor="1"} 1.0',
        'ddfg_actor_weights_version{actor="0"} 5.0',
        'ddfg_actor_weights_versions{actor="0"} 3.0',
        'ddfg_actor_weights_versions{actor="1"} 1.0',
    ):
        assert line in text, (line, text)
