"""RMAPPO (ddfg.algos.rmappo): the behaviour log-probabilities travel with the episode,
PPO's clipped objective at ratio 1 and past the clip, the value normalisation, and an
on-policy local run that learns the one-step game."""

from __future__ import annotations

import pytest
import torch

from ddfg import config as C
from ddfg.algos.rmappo import RunningMoments, ppo_losses
from ddfg.records import read_jsonl
from tests.algos.helpers import HOPP3, play_matrix_game, tiny_batch


@pytest.fixture(scope="module")
def setup():
    torch.manual_seed(0)
    cfg = C.load_config(None, [*HOPP3, "algo.name=rmappo"])
    return tiny_batch(cfg, n=3, store_logp=True)


def test_episodes_carry_the_log_probs_of_the_actions_taken(setup):
    algo, batch = setup
    T, N = batch.T, batch.obs.shape[2]
    assert algo.n_factors == N
    assert torch.equal(batch.adjacency[0, 0], torch.eye(N, dtype=torch.bool))
    with torch.no_grad():
        logp = algo.net.log_probs(batch.obs, batch.actions, batch.avail)[:, :T]
    taken = logp.gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1)
    valid = batch.mask.unsqueeze(-1).expand_as(taken)
    torch.testing.assert_close(taken[valid], batch.graph_logp[:, :T][valid], rtol=1e-5, atol=1e-5)


def test_ppo_losses_at_ratio_one_and_past_the_clip(setup):
    algo, batch = setup
    T = batch.T
    logp_all = algo.net.log_probs(batch.obs, batch.actions, batch.avail)[:, :T]
    old = logp_all.gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1).detach()
    adv = torch.randn(batch.rewards.shape, generator=torch.Generator().manual_seed(0))
    alive = (batch.alive[:, :T] & batch.mask.unsqueeze(-1)).float()
    pg, ent, dev = ppo_losses(logp_all, batch.actions, old, adv, alive, clip=0.2)
    want = -(adv.unsqueeze(-1).expand_as(alive) * alive).sum() / alive.sum()
    torch.testing.assert_close(pg, want)
    assert dev.item() == pytest.approx(0.0, abs=1e-6)
    assert 0 < ent.item() <= torch.log(torch.tensor(float(algo.spec.n_actions))).item() + 1e-6
    # behaviour log-probs far below: ratio > 1 + clip; with positive advantages the clipped
    # surrogate is the minimum and the policy loss has no gradient
    pg, _, _ = ppo_losses(logp_all, batch.actions, old - 5.0, adv.abs(), alive, clip=0.2)
    pg.backward()
    assert all(p.grad is None or p.grad.abs().max() == 0 for p in algo.net.parameters())


def test_value_normalisation_round_trips_and_tracks_the_targets():
    vn = RunningMoments(beta=0.9)
    x = torch.tensor([10.0, 20.0, 30.0])
    for _ in range(200):
        vn.update(x)
    mean, std = vn.stats()
    assert mean.item() == pytest.approx(20.0, rel=1e-3)
    assert std.item() == pytest.approx(x.std(unbiased=False).item(), rel=1e-2)
    torch.testing.assert_close(vn.denormalise(vn.normalise(x)), x)


def test_graph_update_moves_the_policy_and_fits_the_critic(setup):
    algo, batch = setup
    before = algo.critic(batch.state).detach().clone()
    first = algo.graph_update(batch)
    for _ in range(20):
        last = algo.graph_update(batch)
    assert last["loss_v"] < first["loss_v"]
    assert not torch.equal(before, algo.critic(batch.state).detach())
    assert algo.update(batch) == {}  # the Q replay's steps do nothing here


def test_an_on_policy_local_run_settles_on_a_joint_action(tmp_path):
    """On the one-step game the policy's entropy falls and its greedy joint action is pure
    (the optimum 5 or the safe 0; which one varies with the seed, docs/baselines.md)."""
    res = play_matrix_game(
        tmp_path, "rmappo", "run.total_env_steps=3000", "eval.every_env_steps=1500"
    )
    lines = [r for r in read_jsonl(tmp_path / "metrics.jsonl") if "policy_entropy" in r]
    assert lines[-1]["policy_entropy"] < 0.5 * lines[0]["policy_entropy"]
    assert res["test_return_mean"] in (0.0, 5.0)
