"""MADDPG (discrete, Gumbel-softmax actors, central team critic): losses, sampling, targets,
checkpoints, and short local runs on HO-PP and the matrix game."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import torch

from ddfg import config as C
from ddfg.algos import build, known
from ddfg.algos.maddpg import MADDPG, gumbel_softmax_hard, masked_logits
from ddfg.envs.registry import env_spec
from ddfg.records import read_jsonl
from launch.local import train_local
from tests.algos.helpers import TINY3, TRAIN, matrix_game, random_batch

TINY_HOPP = ["algo.name=maddpg", *TINY3]
MATRIX = ["algo.name=maddpg", *matrix_game(800, 400)]


def _tiny_batch(cfg, seed: int = 0):
    torch.manual_seed(seed)
    algo = build(cfg, env_spec(cfg))
    return algo, random_batch(cfg, algo, seed=seed)


def expected_actor_q(algo: MADDPG, batch) -> float:
    """Exact mean over valid (t, i) of E_{a ~ pi_i} Q(s_t, u_{-i} from the buffer, a)."""
    actions, state = batch.actions, batch.state.float()
    B, T, N = actions.shape
    A = algo.spec.n_actions
    with torch.no_grad():
        probs = torch.softmax(
            masked_logits(algo.actor.logits(batch.obs, actions)[:, :T], batch.avail[:, :T]),
            -1,
        )  # [B, T, N, A]
        taken = torch.nn.functional.one_hot(actions, A).float()
        total = torch.zeros(B, T, N)
        for i in range(N):
            for a in range(A):
                joint = taken.clone()
                joint[:, :, i] = 0.0
                joint[:, :, i, a] = 1.0
                total[:, :, i] += probs[:, :, i, a] * algo.critic(state[:, :T], joint)
        w = batch.mask.float().unsqueeze(-1).expand_as(total)
        return float((total * w).sum() / w.sum())


def test_maddpg_is_registered_with_no_factor_graph():
    assert "maddpg" in known()
    cfg = C.load_config(None, TINY_HOPP)
    algo = build(cfg, env_spec(cfg))
    assert isinstance(algo, MADDPG)
    assert algo.n_factors == 0 and algo.make_policy().n_factors == 0
    assert not algo.uses_graph_buffer
    # the family's yaml layer: the paper's 7e-4 for MADDPG
    assert cfg.algo.lr_q == pytest.approx(7e-4) and cfg.algo.lr_actor == pytest.approx(7e-4)


def test_update_on_a_fixed_batch_reduces_the_critic_loss():
    cfg = C.load_config(None, TINY_HOPP + ["algo.lr_q=0.003"])
    algo, batch = _tiny_batch(cfg)
    first = algo.update(batch)
    for _ in range(50):
        last = algo.update(batch)
    assert last["loss_q"] < 0.5 * first["loss_q"]
    for k in ("loss_actor", "actor_q_mean", "grad_norm_q", "grad_norm_actor"):
        assert np.isfinite(last[k]), k


def test_actor_steps_raise_the_expected_q_of_a_fixed_critic():
    cfg = C.load_config(None, TINY_HOPP + ["algo.lr_q=0.003", "algo.lr_actor=0.01"])
    algo, batch = _tiny_batch(cfg, seed=1)
    for _ in range(30):  # a critic that depends on the actions
        algo.critic_step(batch)
    critic = {k: v.clone() for k, v in algo.critic.state_dict().items()}
    grads = [p.grad.clone() for p in algo.critic.parameters()]
    before = expected_actor_q(algo, batch)
    losses = [algo.actor_step(batch)["loss_actor"] for _ in range(30)]
    after = expected_actor_q(algo, batch)
    assert after > before + 1e-3
    assert np.mean(losses[-5:]) < np.mean(losses[:5])
    # the actor step never trains the critic
    for k, v in algo.critic.state_dict().items():
        assert torch.equal(v, critic[k]), k
    assert all(torch.equal(p.grad, g) for p, g in zip(algo.critic.parameters(), grads))


def _random_inputs(policy, B, N, A, O, seed):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randint(0, 2, (B, N, O), generator=g, dtype=torch.uint8)
    avail = torch.rand(B, N, A, generator=g) < 0.5
    avail[..., 4] |= ~avail.any(-1)  # at least one available action per agent
    prev = torch.randint(-1, A, (B, N), generator=g)
    return obs, avail, prev


def test_sampled_actions_are_available_and_greedy_is_the_masked_argmax():
    cfg = C.load_config(None, TINY_HOPP)
    spec = env_spec(cfg)
    algo = build(cfg, spec)
    torch.nn.init.normal_(algo.actor.head.weight, std=2.0)  # logits far from uniform
    pol = algo.make_policy()
    B, N, A, O = 64, spec.n_agents, spec.n_actions, spec.obs_dim
    obs, avail, prev = _random_inputs(pol, B, N, A, O, seed=3)
    state, alive = torch.zeros(B, spec.state_dim), torch.ones(B, N, dtype=torch.bool)
    h0 = pol.initial_state(B)
    gen = torch.Generator().manual_seed(0)
    for eps in (0.05, 0.5, 1.0):
        for _ in range(20):
            out = pol.act(obs, state, avail, alive, prev, h0, epsilon=eps, generator=gen)
            assert avail.gather(-1, out.actions.unsqueeze(-1)).all()
    out = pol.act(obs, state, avail, alive, prev, h0, epsilon=0.0)
    with torch.no_grad():
        h, _ = pol.rnn.step(obs, prev, h0)
        logits = pol.head(h)
    expect = logits.masked_fill(~avail, -math.inf).argmax(-1)
    assert torch.equal(out.actions, expect)
    assert avail.gather(-1, out.actions.unsqueeze(-1)).all()
    assert out.adjacency.shape == (B, N, 0) and out.adjacency.dtype == torch.bool
    assert out.logp.shape == (B, 0)


def test_gumbel_samples_follow_the_masked_softmax():
    logits = torch.tensor([0.5, -1.0, 2.0, 0.0, 1.0])
    avail = torch.tensor([True, True, False, True, True])
    n = 40_000
    gen = torch.Generator().manual_seed(0)
    _, idx = gumbel_softmax_hard(logits.expand(n, -1), avail.expand(n, -1), 0.5, gen)
    freq = torch.bincount(idx, minlength=5).float() / n
    probs = torch.softmax(logits.masked_fill(~avail, -math.inf), -1)
    assert freq[2] == 0
    assert torch.allclose(freq, probs, atol=0.015)


def test_gumbel_softmax_sample_is_one_hot_forward_and_carries_a_gradient():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(32, 3, 6, generator=g, requires_grad=True)
    avail = torch.rand(32, 3, 6, generator=g) < 0.6
    avail[..., 0] = True
    y, idx = gumbel_softmax_hard(logits, avail, 1.0, torch.Generator().manual_seed(1))
    assert ((y == 0) | (y == 1)).all()
    assert torch.equal(y.sum(-1), torch.ones(32, 3))
    assert torch.equal(y.argmax(-1), idx)
    assert avail.gather(-1, idx.unsqueeze(-1)).all()
    weights = torch.randn(6, generator=g)
    (y * weights).sum().backward()
    grad = logits.grad
    assert grad is not None and grad[avail].abs().sum() > 0
    assert torch.equal(grad[~avail], torch.zeros_like(grad[~avail]))  # masked: no gradient


def test_soft_target_update_moves_the_targets_by_tau():
    tau = 0.25
    cfg = C.load_config(None, TINY_HOPP + [f"algo.maddpg_tau={tau}"])
    algo, batch = _tiny_batch(cfg)
    old_a = [p.clone() for p in algo.target_actor.parameters()]
    old_c = [p.clone() for p in algo.target_critic.parameters()]
    algo.update(batch)  # the gradient step, then the soft update on the new online weights
    moved = 0.0
    for online, target, old in (
        (algo.actor, algo.target_actor, old_a),
        (algo.critic, algo.target_critic, old_c),
    ):
        for p, pt, p0 in zip(online.parameters(), target.parameters(), old):
            assert torch.allclose(pt, p0 + tau * (p - p0), atol=1e-6)
            moved += float((pt - p0).abs().sum())
    assert moved > 0
    assert algo.steps == 1


def test_checkpoint_round_trip_and_published_weights():
    cfg = C.load_config(None, TINY_HOPP)
    algo, batch = _tiny_batch(cfg)
    for _ in range(3):
        algo.update(batch)
    buf = io.BytesIO()
    torch.save(algo.state_dict(), buf)
    buf.seek(0)
    state = torch.load(buf, weights_only=True)
    other = build(cfg, env_spec(cfg))
    other.load_state_dict(state)
    assert other.steps == algo.steps
    with torch.no_grad():
        for net in ("actor", "target_actor"):
            assert torch.equal(
                getattr(algo, net).logits(batch.obs, batch.actions),
                getattr(other, net).logits(batch.obs, batch.actions),
            )
        joint = torch.nn.functional.one_hot(batch.actions, algo.spec.n_actions).float()
        s = batch.state[:, :-1]
        for net in ("critic", "target_critic"):
            assert torch.equal(getattr(algo, net)(s, joint), getattr(other, net)(s, joint))
    # the optimisers came back too: the next step is the same
    torch.manual_seed(5)
    s1 = algo.update(batch)
    torch.manual_seed(5)
    s2 = other.update(batch)
    assert s1 == pytest.approx(s2, rel=1e-5, abs=1e-7)

    # what actors receive: numpy tensors -> the same actions (greedy and sampled)
    pol = other.make_policy()
    pol.load_weights({k: v.numpy() for k, v in algo.weights().items()})
    ref = algo.make_policy()
    spec = algo.spec
    B = 16
    obs, avail, prev = _random_inputs(pol, B, spec.n_agents, spec.n_actions, spec.obs_dim, 7)
    args = (
        obs,
        torch.zeros(B, spec.state_dim),
        avail,
        torch.ones(B, spec.n_agents, dtype=torch.bool),
        prev,
        pol.initial_state(B),
    )
    for eps in (0.0, 0.3):
        a = ref.act(*args, epsilon=eps, generator=torch.Generator().manual_seed(2))
        b = pol.act(*args, epsilon=eps, generator=torch.Generator().manual_seed(2))
        assert torch.equal(a.actions, b.actions) and torch.equal(a.hidden, b.hidden)


def test_trains_a_tiny_hopp_locally(tmp_path):
    run = tmp_path / "run"
    cfg = C.load_config(None, TINY_HOPP + TRAIN + [f"run.dir={run}"])
    res = train_local(cfg)
    assert np.isfinite(res["test_return_mean"])
    lines = read_jsonl(run / "metrics.jsonl")
    end = lines[-1]
    assert end["env_steps"] >= 2000 and end["updates"] > 0
    trained = [r for r in lines if "loss_q" in r]
    assert trained and all(
        np.isfinite(r["loss_q"]) and np.isfinite(r["loss_actor"]) for r in trained
    )
    assert (run / "checkpoints" / "latest.pt").exists()


def test_one_step_matrix_game_runs(tmp_path):
    run = tmp_path / "matrix"
    cfg = C.load_config(None, MATRIX + [f"run.dir={run}"])
    res = train_local(cfg)
    assert np.isfinite(res["test_return_mean"])
    lines = read_jsonl(run / "metrics.jsonl")
    assert lines[-1]["updates"] > 0
