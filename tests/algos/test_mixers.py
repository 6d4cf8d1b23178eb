"""The value-factorisation baselines (vdn, qmix, cw_qmix, ow_qmix, qtran, qplex): losses go
down, the mixers' invariants hold, VDN is DDFG without sampled factors, checkpoints round-trip,
and each one trains through ``train_local`` on tiny HO-PP and on the matrix game."""

from __future__ import annotations

import io
import itertools
import math

import numpy as np
import pytest
import torch

from ddfg import config as C
from ddfg.algos import build
from ddfg.algos.ops import masked_argmax, prev_actions
from ddfg.algos.qplex import QPLEX
from ddfg.envs.registry import env_spec, make_batch_env
from ddfg.method.factors import build_factors
from ddfg.method.mixers import QMixer, QPlexMixer
from ddfg.records import read_jsonl
from launch.local import train_local
from tests.algos.helpers import TINY3, TRAIN, greedy_joint_action, matrix_game, random_batch

ALGOS = ["vdn", "qmix", "cw_qmix", "ow_qmix", "qtran", "qplex"]
TINY_HOPP = TINY3


def tiny(name: str, *extra: str) -> C.Config:
    return C.load_config(None, TINY_HOPP + [f"algo.name={name}", *extra])


def randomise(module: torch.nn.Module, seed: int, std: float = 1.0) -> None:
    """Overwrite every parameter with N(0, std^2): far from the near-zero initialisation."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * std)


def act_sequence(policy, batch, b: int = 0):
    """Greedy actions and hidden states of ``policy`` along episode b's stored observations."""
    obs, state, avail = (
        batch.obs[b : b + 1],
        batch.state[b : b + 1],
        batch.avail[b : b + 1],
    )
    actions = batch.actions[b : b + 1]
    T = int(batch.lengths[b])
    hidden = policy.initial_state(1)
    prev = torch.full((1, obs.shape[2]), -1, dtype=torch.long)
    alive = torch.ones(1, obs.shape[2], dtype=torch.bool)
    outs, hiddens = [], []
    for t in range(T + 1):
        out = policy.act(obs[:, t], state[:, t], avail[:, t], alive, prev, hidden)
        outs.append(out.actions)
        hiddens.append(out.hidden)
        hidden = out.hidden
        if t < T:
            prev = actions[:, t]
    return torch.cat(outs), torch.cat(hiddens)


# ---------------------------------------------------------------------------- losses


@pytest.mark.parametrize("name", ALGOS)
def test_update_on_a_fixed_batch_reduces_the_loss(name):
    cfg = tiny(name)
    torch.manual_seed(0)
    algo = build(cfg, env_spec(cfg))
    batch = random_batch(cfg, algo)
    first = algo.update(batch)
    for _ in range(40):
        last = algo.update(batch)
    assert last["loss_q"] < 0.5 * first["loss_q"], (first, last)
    assert all(np.isfinite(v) for v in last.values())


def test_policy_contract():
    cfg = tiny("qmix")
    algo = build(cfg, env_spec(cfg))
    assert algo.n_factors == 0 and not algo.uses_graph_buffer
    pol = algo.make_policy()
    assert pol.n_factors == 0 and not any(p.requires_grad for p in pol.parameters())
    # the mixer is learner-only: actors receive the agent networks alone
    assert set(algo.weights()) == set(pol.state_dict())
    assert not any(k.startswith(("mixer", "hyper")) for k in algo.weights())
    env = make_batch_env(cfg.env, 5, 0)
    obs, state, avail = (np.array(x) for x in env.reset())
    out = pol.act(obs, state, avail, env.alive(), torch.full((5, 3), -1), pol.initial_state(5))
    assert out.adjacency.shape == (5, 3, 0) and out.adjacency.dtype == torch.bool
    assert out.logp.shape == (5, 0)
    av = torch.as_tensor(avail, dtype=torch.bool)
    assert av.gather(-1, out.actions.unsqueeze(-1)).all()  # greedy never picks unavailable
    rnd = pol.act(
        obs,
        state,
        avail,
        env.alive(),
        torch.full((5, 3), -1),
        pol.initial_state(5),
        epsilon=1.0,
        generator=torch.Generator().manual_seed(1),
    )
    assert av.gather(-1, rnd.actions.unsqueeze(-1)).all()


# ---------------------------------------------------------------------------- invariants


@pytest.mark.parametrize("seed", range(3))
def test_qmix_q_tot_is_monotone_in_each_q_i(seed):
    N, S, G = 4, 6, 256
    mixer = QMixer(N, S, embed=8, hyper=16)
    randomise(mixer, seed)
    g = torch.Generator().manual_seed(100 + seed)
    state = torch.randn(G, S, generator=g)
    q = torch.randn(G, N, generator=g) * 3
    with torch.no_grad():
        base = mixer(q, state)
        rose = 0
        for i in range(N):
            up = q.clone()
            up[:, i] += torch.rand(G, generator=g) * 2
            new = mixer(up, state)
            assert (new >= base - 1e-5).all()
            rose += int((new > base + 1e-4).sum())
    assert rose > 0  # not trivially constant
    # and the gradient: dQ_tot/dq_i >= 0 everywhere
    q.requires_grad_(True)
    (grad,) = torch.autograd.grad(mixer(q, state).sum(), q)
    assert (grad >= 0).all()


def _all_joint_actions(N: int, A: int) -> torch.Tensor:
    return torch.tensor(list(itertools.product(range(A), repeat=N)))  # [A^N, N]


@pytest.mark.parametrize("seed", range(3))
def test_qplex_greedy_joint_action_is_the_per_agent_argmax(seed):
    """On random utilities, availabilities, states and mixer weights, Q_tot at the per-agent
    argmax equals the max of Q_tot over every available joint action (brute force)."""
    N, A, S, G, K = 3, 4, 5, 64, 4
    mixer = QPlexMixer(N, A, S, embed=8, hyper=16, heads=K)
    randomise(mixer, seed)
    g = torch.Generator().manual_seed(200 + seed)
    q = torch.randn(G, N, A, generator=g) * 2
    state = torch.randn(G, S, generator=g)
    avail = torch.rand(G, N, A, generator=g) < 0.7
    avail[..., 0] |= ~avail.any(-1)  # at least one available action per agent
    greedy = masked_argmax(q, avail)
    joint = _all_joint_actions(N, A)  # [J, N]
    J = joint.shape[0]
    u = joint.unsqueeze(0).expand(G, J, N)
    ok = avail.unsqueeze(1).expand(G, J, N, A).gather(-1, u.unsqueeze(-1)).squeeze(-1).all(-1)
    with torch.no_grad():
        q_all = QPLEX.q_tot(
            mixer,
            q.unsqueeze(1).expand(G, J, N, A),
            u,
            avail.unsqueeze(1).expand(G, J, N, A),
            state.unsqueeze(1).expand(G, J, S),
        )
        q_greedy = QPLEX.q_tot(mixer, q, greedy, avail, state)
    best = torch.where(ok, q_all, float("-inf")).amax(-1)
    assert torch.allclose(q_greedy, best, atol=1e-5, rtol=1e-6)
    # the brute-force argmax is the greedy action wherever the maximum is unique enough
    arg = torch.where(ok, q_all, float("-inf")).argmax(-1)
    second = torch.where(ok, q_all, float("-inf")).topk(2, -1).values[:, 1]
    clear = (best - second) > 1e-4
    assert clear.sum() > G // 2
    assert torch.equal(joint[arg][clear], greedy[clear])


def test_qplex_algorithm_q_tot_is_maximised_by_its_actors_choice():
    """The trained QPLEX on tiny HO-PP: at every stored step, Q_tot at the policy's greedy
    joint action is the max over all 6^3 joint actions of the learner's mixer."""
    cfg = tiny("qplex")
    torch.manual_seed(0)
    algo = build(cfg, env_spec(cfg))
    batch = random_batch(cfg, algo, n=4)
    for _ in range(10):
        algo.update(batch)
    randomise(algo.mixer, 3, std=0.5)  # mixer weights far from their small initialisation
    s = algo.step(batch)
    T1 = s.q.shape[1]
    q, avail, state = (x.reshape(-1, *x.shape[2:]) for x in (s.q.detach(), s.avail, s.state))
    G, N, A = q.shape
    greedy = masked_argmax(q, avail)
    joint = _all_joint_actions(N, A)
    J = joint.shape[0]
    u = joint.unsqueeze(0).expand(G, J, N)
    ok = avail.unsqueeze(1).expand(G, J, N, A).gather(-1, u.unsqueeze(-1)).squeeze(-1).all(-1)
    with torch.no_grad():
        q_all = QPLEX.q_tot(
            algo.mixer,
            q.unsqueeze(1).expand(G, J, N, A),
            u,
            avail.unsqueeze(1).expand(G, J, N, A),
            state.unsqueeze(1).expand(G, J, state.shape[-1]),
        )
        q_greedy = QPLEX.q_tot(algo.mixer, q, greedy, avail, state)
    best = torch.where(ok, q_all, float("-inf")).amax(-1)
    assert torch.allclose(q_greedy, best, atol=1e-5)
    # and the actors' policy picks that greedy joint action
    acted, _ = act_sequence(algo.make_policy(), batch, b=0)
    L = acted.shape[0]
    assert torch.equal(acted, greedy.reshape(-1, T1, N)[0, :L])


# ---------------------------------------------------------------------------- VDN = DDFG(none)


def _ddfg_q_tot(ddfg, batch) -> torch.Tensor:
    """DDFG's Q_tot at the batch's actions, [B, T]."""
    obs, actions = batch.obs, batch.actions.long()
    B, T1, N = obs.shape[:3]
    with torch.no_grad():
        h = ddfg.net.rnn(obs, prev_actions(actions))
        adj = batch.adjacency.reshape(B * T1, N, -1)
        f = build_factors(
            ddfg.net.heads, h.reshape(B * T1, N, -1), adj, max_order=1, scaling=ddfg.net.scaling
        )
        taken = torch.cat([actions, torch.zeros(B, 1, N, dtype=torch.long)], 1)
        return f.value_at(taken.reshape(B * T1, N)).reshape(B, T1)[:, :-1]


def test_vdn_equals_ddfg_without_sampled_factors():
    """Same parameters: same Q_tot, same greedy actions, same loss (two steps, so the
    gradients and optimiser agree too). With qtot_scaling=sum DDFG(none) is VDN exactly;
    with mean it is VDN whose head is divided by N."""
    cfg_v = tiny("vdn", "algo.lr_q=0.001")
    cfg_d = C.load_config(
        None,
        TINY_HOPP
        + [
            "algo.graph_policy=none",
            "algo.qtot_scaling=sum",
            "algo.lr_q=0.001",
            "algo.td_over_weight=1",  # VDN's plain MSE loss
            "algo.cp_rank=1",  # VDN's one utility head (rank K: K slots per order)
        ],
    )
    spec = env_spec(cfg_v)
    torch.manual_seed(0)
    vdn = build(cfg_v, spec)
    torch.manual_seed(1)
    ddfg = build(cfg_d, spec)
    assert set(vdn.net.state_dict()) == set(ddfg.net.state_dict())
    ddfg.net.load_state_dict(vdn.net.state_dict())
    ddfg.target.load_state_dict(vdn.target.state_dict())
    batch = random_batch(cfg_v, vdn)
    assert batch.adjacency.shape[-1] == 0 and ddfg.n_factors == 0

    mask = batch.mask
    q_v, q_d = vdn.joint_q(batch), _ddfg_q_tot(ddfg, batch)
    assert torch.allclose(q_v[mask], q_d[mask], atol=1e-6, rtol=1e-6)
    assert q_v[mask].abs().max() > 0  # not vacuous
    a_v, h_v = act_sequence(vdn.make_policy(), batch)
    a_d, h_d = act_sequence(ddfg.make_policy(), batch)
    assert torch.equal(a_v, a_d) and torch.allclose(h_v, h_d)
    for _ in range(2):
        lv, ld = vdn.update(batch)["loss_q"], ddfg.update(batch)["loss_q"]
        assert lv == pytest.approx(ld, rel=1e-5)

    # the default mean scaling: DDFG's Q_tot = (1/N) sum_i Q_i, i.e. VDN with head / N
    cfg_m = C.load_config(None, TINY_HOPP + ["algo.graph_policy=none", "algo.cp_rank=1"])
    mean = build(cfg_m, spec)
    mean.net.load_state_dict(vdn.net.state_dict())
    N = spec.n_agents
    with torch.no_grad():
        for p in vdn.net.heads.parameters():
            p.div_(N)
    q_m = _ddfg_q_tot(mean, batch)
    assert torch.allclose(vdn.joint_q(batch)[mask], q_m[mask], atol=1e-6, rtol=1e-5)


# ---------------------------------------------------------------------------- checkpoints


@pytest.mark.parametrize("name", ALGOS)
def test_checkpoint_round_trip(name):
    cfg = tiny(name)
    spec = env_spec(cfg)
    torch.manual_seed(0)
    algo = build(cfg, spec)
    batch = random_batch(cfg, algo, n=4)
    for _ in range(3):
        algo.update(batch)
    algo.on_episodes(cfg.algo.target_update_episodes)  # targets differ from the start
    algo.update(batch)
    buf = io.BytesIO()
    torch.save(algo.state_dict(), buf)
    buf.seek(0)
    torch.manual_seed(123)
    fresh = build(cfg, spec)
    assert not torch.allclose(fresh.joint_q(batch), algo.joint_q(batch))
    fresh.load_state_dict(torch.load(buf, weights_only=True))
    assert torch.equal(fresh.joint_q(batch), algo.joint_q(batch))
    a1, h1 = act_sequence(algo.make_policy(), batch)
    a2, h2 = act_sequence(fresh.make_policy(), batch)
    assert torch.equal(a1, a2) and torch.equal(h1, h2)
    # targets and optimiser state came along: the next update is the same
    assert fresh.update(batch) == pytest.approx(algo.update(batch), rel=1e-5)


# ---------------------------------------------------------------------------- end to end


@pytest.mark.parametrize("name", ALGOS)
def test_trains_locally_on_tiny_hopp(name, tmp_path):
    cfg = C.load_config(None, TINY_HOPP + TRAIN + [f"algo.name={name}", f"run.dir={tmp_path}"])
    res = train_local(cfg)
    assert math.isfinite(res["test_return_mean"])
    lines = read_jsonl(tmp_path / "metrics.jsonl")
    end = lines[-1]
    assert end["env_steps"] >= 2000 and end["updates"] > 0
    trained = [r for r in lines if "loss_q" in r]
    assert trained and all(math.isfinite(r["loss_q"]) for r in trained)
    assert (tmp_path / "checkpoints" / "latest.pt").exists()


RO_GAME = matrix_game(480, 400, "run.seed=0")


@pytest.mark.parametrize("name", ALGOS)
def test_relative_overgeneralisation_game_runs(name, tmp_path):
    """The one-step three-agent RO game runs end to end (who finds the optimum is measured in
    docs/baselines.md, not asserted here)."""
    cfg = C.load_config(None, RO_GAME + [f"algo.name={name}", f"run.dir={tmp_path}"])
    res = train_local(cfg)
    assert math.isfinite(res["test_return_mean"])
    assert read_jsonl(tmp_path / "metrics.jsonl")[-1]["updates"] > 0
    joint = greedy_joint_action(tmp_path)
    assert len(joint) == 3 and all(0 <= u < 2 for u in joint)
