"""``ddfg.algos.acting_policy``: the acting network of a family, built without its learner
side (what actors run), interchangeable with the learner's ``make_policy``."""

from __future__ import annotations

import pytest
import torch

import ddfg.algos as algos
from ddfg import config as C
from ddfg.envs.registry import env_spec, make_batch_env
from ddfg.rollout import ActorWorker

SMALL = ["env.grid_size=5", "env.n_agents=3", "env.n_prey=2", "env.max_steps=10"]


@pytest.mark.parametrize("name", algos.known())
def test_the_acting_policy_is_the_learners_policy_without_the_learner(name, monkeypatch):
    """Per family: no ``Algorithm`` is built (its ``__init__``, which makes the optimisers
    and target networks, is never called); the policy has the class, tensor names, shapes
    and dtypes of ``make_policy``'s, takes no gradients, and with the learner's weights
    loaded acts exactly as the learner's own copy."""
    cfg = C.load_config(None, [f"algo.name={name}", *SMALL])
    spec = env_spec(cfg)
    torch.manual_seed(0)
    algo = algos.build(cfg, spec)
    ref = algo.make_policy()

    def no_learner(self, *args, **kwargs):
        raise AssertionError("acting_policy built the learner's side")

    monkeypatch.setattr(algos.Algorithm, "__init__", no_learner)
    monkeypatch.setattr(algos.get(name), "__init__", no_learner)
    pol = algos.acting_policy(cfg, spec)
    monkeypatch.undo()
    assert type(pol) is type(ref)
    got, want = pol.state_dict(), ref.state_dict()
    assert list(got) == list(want)
    assert all(got[k].shape == want[k].shape and got[k].dtype == want[k].dtype for k in want)
    assert not any(p.requires_grad for p in pol.parameters())
    pol.load_weights(algo.weights())
    a = ActorWorker(make_batch_env(cfg.env, 2, 3), ref, seed=1, epsilon=0.2)
    b = ActorWorker(make_batch_env(cfg.env, 2, 3), pol, seed=1, epsilon=0.2)
    for _ in range(12):
        a.step(), b.step()
        assert torch.equal(a.prev, b.prev)
