"""Per-episode action-bias exploration (``algo.explore_bias_std``): each env leans towards
the same actions for a whole episode, redrawn at each episode start; off, it changes nothing."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ddfg import config as C
from ddfg.algos import build
from ddfg.algos.base import relative_action_bias
from ddfg.envs.registry import env_spec, make_batch_env
from ddfg.rollout import ActorWorker

TINY = ["env.grid_size=5", "env.n_agents=3", "env.n_prey=2", "env.max_steps=15", "algo.n_factors=2"]


def _worker(algo_name: str, explore_bias: float, seed: int = 1) -> ActorWorker:
    tiny = TINY if algo_name == "ddfg" else TINY[:-1]  # n_factors: DDFG's key
    cfg = C.load_config(None, tiny + [f"algo.name={algo_name}"])
    algo = build(cfg, env_spec(cfg))
    torch.manual_seed(0)  # same weights for every worker built here
    policy = algo.make_policy()
    return ActorWorker(
        make_batch_env(cfg.env, 4, 3), policy, seed=seed, epsilon=0.0, explore_bias=explore_bias
    )


def test_relative_bias_against_brute_force():
    g = torch.Generator().manual_seed(0)
    B, N, A = 3, 4, 5
    u = torch.randn(B, N, A, generator=g)
    avail = torch.rand(B, N, A, generator=g) > 0.4
    avail[..., 0] = True
    avail[0, 0] = False
    avail[0, 0, 2] = True  # one agent with a single available action: spread 0
    z = torch.randn(B, A, generator=g)
    out = relative_action_bias(u, avail, z)
    for b in range(B):
        for i in range(N):  # the env's z, times the agent's std over its available actions
            spread = float(np.std(u[b, i][avail[b, i]].double().numpy()))
            assert torch.allclose(out[b, i], spread * z[b], atol=1e-6)
    assert torch.equal(out[0, 0], torch.zeros(A))  # one available action: no bias
    assert torch.equal(relative_action_bias(u * 0, avail, z), torch.zeros(B, N, A))


@pytest.mark.parametrize("algo_name", ["ddfg", "vdn"])
def test_a_dominant_bias_makes_each_episode_lean_one_way(algo_name):
    """With a bias far above the utilities, every agent of an env takes the available action
    its episode's z ranks highest, at every step; a new episode draws a new z."""
    w = _worker(algo_name, explore_bias=1e6)
    zs, checked = [], 0
    for _ in range(60):
        z, avail = w.bias_z.clone(), torch.as_tensor(w.avail, dtype=torch.bool)
        zs.append(z)
        w.step()
        keep = w.t > 0  # an env that just reset forgot its last action: skip it this step
        expect = torch.where(avail, z.unsqueeze(1).expand_as(avail), -torch.inf).argmax(-1)
        got = w.prev
        assert torch.equal(got[torch.from_numpy(keep)], expect[torch.from_numpy(keep)])
        checked += int(keep.sum())
    assert checked > 100
    # z changes at episode starts (60 steps of 15-step episodes: 4 or more per env)
    distinct = {tuple(np.round(z[0].numpy(), 6)) for z in zs}
    assert len(distinct) >= 4


def test_only_the_given_share_of_episodes_gets_a_bias():
    cfg = C.load_config(None, TINY)
    policy = build(cfg, env_spec(cfg)).make_policy()
    w = ActorWorker(
        make_batch_env(cfg.env, 4, 3), policy, seed=1, explore_bias=1.0, explore_bias_prob=0.3
    )
    biased = [bool(w._draw_bias(1).abs().sum() > 0) for _ in range(2000)]
    assert 0.25 < np.mean(biased) < 0.35


def test_off_the_bias_changes_nothing():
    """explore_bias 0 draws nothing: the same actions as a worker built without it."""
    cfg = C.load_config(None, TINY)
    algo = build(cfg, env_spec(cfg))
    policy = algo.make_policy()
    a = ActorWorker(make_batch_env(cfg.env, 4, 3), policy, seed=1, epsilon=0.3)
    b = ActorWorker(make_batch_env(cfg.env, 4, 3), policy, seed=1, epsilon=0.3, explore_bias=0)
    assert b.bias_z is None
    for _ in range(30):
        a.step(), b.step()
        assert torch.equal(a.prev, b.prev)


def test_families_without_a_bias_say_so():
    with pytest.raises(C.ConfigError, match="algo.explore_bias_std"):
        C.load_config(None, ["algo.name=dcg", "algo.explore_bias_std=1"])
    with pytest.raises(C.ConfigError, match="explore_bias_std"):
        C.load_config(None, ["algo.explore_bias_std=-1"])


def test_an_annealed_bias_leans_until_its_schedule_ends_then_acts_as_without_it():
    """explore_bias_anneal_*: the schedule by the learner's env steps. At full strength a
    dominant bias decides every action; once annealed to 0 the worker acts exactly as one
    built without a bias, though it still draws z (its streams stay those of a biased run)."""
    from ddfg.rollout import make_actor

    over = ["algo.explore_bias_std=1000000", "algo.explore_bias_anneal_start=100"]
    cfg = C.load_config(None, TINY + over + ["algo.explore_bias_anneal_steps=50"])
    policy = build(cfg, env_spec(cfg)).make_policy()
    w = make_actor(cfg, policy, actor_id=0, incarnation=0)
    for steps, std in ((99, 1e6), (125, 5e5), (150, 0)):
        w.global_env_steps = steps
        assert w.bias_scale() == std
    w.global_env_steps = 0  # before the anneal: each agent follows its episode's z
    z, avail = w.bias_z.clone(), torch.as_tensor(w.avail, dtype=torch.bool)
    acting = w.schedules  # ddfg.schedule.acting_values of cfg.algo

    def greedy(steps, state):  # the bias schedule, without epsilon
        return {**acting(steps, state), "epsilon": 0.0}

    w.schedules = greedy
    w.step()
    keep = torch.from_numpy(w.t > 0)  # an env cut by the stagger forgot its last action
    expect = torch.where(avail, z.unsqueeze(1).expand_as(avail), -torch.inf).argmax(-1)
    assert keep.sum() >= 2 and torch.equal(w.prev[keep], expect[keep])
    # past the anneal: the same actions as a bias-free worker with the same weights
    ref = ActorWorker(make_batch_env(cfg.env, 4, 3), policy, seed=1, epsilon=0.0)
    late = ActorWorker(make_batch_env(cfg.env, 4, 3), policy, seed=1, schedules=greedy)
    late.global_env_steps = 150
    assert late.bias_z is not None
    for _ in range(30):
        ref.step(), late.step()
        assert torch.equal(ref.prev, late.prev)
    with pytest.raises(C.ConfigError, match="explore_bias_anneal_steps"):
        C.load_config(None, ["algo.explore_bias_anneal_steps=-1"])


LATE_BIAS = ["algo.explore_bias_std=2", "algo.explore_bias_anneal_start=1000"] + [
    "algo.explore_bias_anneal_steps=100"
]


def test_the_late_switch_holds_the_bias_until_the_learner_starts_the_late_phase():
    """With ``algo.late_switch_return`` the actors' bias schedule (full, then annealed from
    explore_bias_anneal_start) waits for the learner's ``late_start`` (the schedule state
    published with the weights) and counts from it."""
    from ddfg.rollout import make_actor

    cfg = C.load_config(None, TINY + LATE_BIAS + ["algo.late_switch_return=10"])
    policy = build(cfg, env_spec(cfg)).make_policy()
    w = make_actor(cfg, policy, actor_id=0, incarnation=0)
    tensors = {k: v.clone() for k, v in policy.state_dict().items()}
    w.set_weights(tensors, 1, global_env_steps=5000)  # far past 1000: no late_start yet
    assert w.bias_scale() == 2.0
    w.set_weights(tensors, 2, global_env_steps=5000, schedule_state={"late_start": -1.0})
    assert w.bias_scale() == 2.0
    fired = {"late_start": 5000.0}
    w.set_weights(tensors, 3, global_env_steps=5050, schedule_state=fired)  # halfway down
    assert w.bias_scale() == pytest.approx(1.0)
    w.set_weights(tensors, 4, global_env_steps=5100, schedule_state=fired)
    assert w.bias_scale() == 0.0
    fixed = make_actor(C.load_config(None, TINY + LATE_BIAS), policy, actor_id=0, incarnation=0)
    # no switch: by steps
    fixed.set_weights(tensors, 1, global_env_steps=1050, schedule_state={"late_start": -1.0})
    assert fixed.bias_scale() == pytest.approx(1.0)
