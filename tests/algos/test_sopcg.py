"""SOP-CG: the per-step graph is a maximum spanning tree (or a matching) of the pair
weights, the joint action is the exact argmax on it, Q is a plain sum; losses go down;
tiny end-to-end runs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from ddfg import config as C
from ddfg.algos import build
from ddfg.envs.registry import env_spec, make_batch_env
from ddfg.method.coordination import max_pair_payoff, max_spanning_tree, pair_index
from tests.algos.helpers import (
    TINY,
    losses_go_down,
    play_matrix_game,
    tiny_batch,
    train_tiny_hopp,
)


def _acting(graph: str, n_agents=4, seed=0):
    """A sopcg policy with sizeable payoffs, its hidden states on fresh observations and
    what it does there (epsilon 0)."""
    cfg = C.load_config(
        None, TINY + ["algo.name=sopcg", f"algo.sopcg_graph={graph}", f"env.n_agents={n_agents}"]
    )
    torch.manual_seed(seed)
    algo = build(cfg, env_spec(cfg))
    pol = algo.make_policy()
    with torch.no_grad():
        for p in pol.heads.parameters():
            p.normal_(0.0, 0.5)
    env = make_batch_env(cfg.env, 6, seed)
    obs, state, avail = (np.array(x) for x in env.reset())
    prev = torch.full((6, n_agents), -1)
    h0 = pol.initial_state(6)
    out = pol.act(obs, state, avail, np.array(env.alive()), prev, h0)
    h, _ = pol.rnn.step(torch.as_tensor(obs), prev, h0)
    return pol, h, torch.as_tensor(avail, dtype=torch.bool), out


def _best_joint_value(pol, h, adj, avail):
    """Brute force: max of Q(u; G) over all available joint actions, per graph."""
    G, N, A = avail.shape
    f = pol.factors(h, adj)
    joint = torch.tensor(list(itertools.product(range(A), repeat=N)))
    vals = torch.stack([f.value_at(u.expand(G, N)) for u in joint], 1)  # [G, J]
    ok = torch.stack([avail[:, torch.arange(N), u].all(-1) for u in joint], 1)
    return vals.masked_fill(~ok, float("-inf")).max(1).values, f


def test_n_factors_by_graph_class():
    for graph, m in (("tree", 8), ("matching", 4)):
        cfg = C.load_config(None, ["algo.name=sopcg", f"algo.sopcg_graph={graph}"])
        assert build(cfg, env_spec(cfg)).n_factors == m


def test_the_graph_is_a_maximum_spanning_tree_and_the_action_its_exact_argmax():
    pol, h, avail, out = _acting("tree")
    G, N, M = out.adjacency.shape
    assert M == N - 1 and (out.adjacency.sum(1) == 2).all()
    tables = pol.pair_payoffs(h)
    weights = max_pair_payoff(tables, avail)
    want = max_spanning_tree(weights)
    pairs = {tuple(p): i for i, p in enumerate(pair_index(N).tolist())}
    for g in range(G):
        got = sorted(tuple(np.flatnonzero(out.adjacency[g, :, c])) for c in range(M))
        assert got == sorted(tuple(e) for e in want[g].tolist())
        # the tree's payoff weight is the best over all spanning trees of the complete graph
        w = {e: float(weights[g, e[0], e[1]]) for e in pairs}
        best = max(
            sum(w[e] for e in t) for t in itertools.combinations(pairs, N - 1) if _connected(t, N)
        )
        assert sum(w[e] for e in got) == pytest.approx(best, rel=1e-5)
    best, f = _best_joint_value(pol, h, out.adjacency, avail)
    assert avail.gather(2, out.actions.unsqueeze(-1)).all()
    torch.testing.assert_close(f.value_at(out.actions), best)


def _connected(edges, N) -> bool:
    reach, frontier = {0}, [0]
    while frontier:
        v = frontier.pop()
        for a, b in edges:
            for x, y in ((a, b), (b, a)):
                if x == v and y not in reach:
                    reach.add(y)
                    frontier.append(y)
    return len(reach) == N


def test_matching_pairs_every_agent_at_most_once_and_is_solved_exactly():
    pol, h, avail, out = _acting("matching", n_agents=5)
    G, N, M = out.adjacency.shape
    assert M == 2 and (out.adjacency.sum(1) == 2).all()
    assert (out.adjacency.sum(2) <= 1).all()  # disjoint pairs
    best, f = _best_joint_value(pol, h, out.adjacency, avail)
    torch.testing.assert_close(f.value_at(out.actions), best)


def test_q_is_the_plain_sum_of_utilities_and_payoffs():
    pol, h, avail, out = _acting("tree")
    f = pol.factors(h, out.adjacency)
    g = f.graph()
    G, N, A = g.unary.shape
    u = out.actions
    want = g.unary.gather(2, u.unsqueeze(-1)).squeeze(-1).sum(-1)
    raw = pol.pair_payoffs(h)  # unscaled tables of every pair
    idx = {tuple(p): i for i, p in enumerate(pair_index(N).tolist())}
    for c in range(N - 1):
        for gi in range(G):
            i, j = np.flatnonzero(out.adjacency[gi, :, c])
            want[gi] += raw[gi, idx[(i, j)], u[gi, i], u[gi, j]]
    torch.testing.assert_close(f.value_at(u), want)
    unary = pol.heads.dense(pol.heads.cp(h, 1))  # unscaled utilities [G, N, A]
    torch.testing.assert_close(g.unary, unary)


@pytest.mark.parametrize("graph", ["tree", "matching"])
def test_update_on_a_fixed_batch_reduces_the_td_loss(graph):
    cfg = C.load_config(None, TINY + ["algo.name=sopcg", f"algo.sopcg_graph={graph}"])
    algo, batch, _, _ = losses_go_down(cfg)
    # the batch carries the graphs the policy acted on: trees of N-1 edges on real steps
    adj, lengths = batch.adjacency, batch.lengths
    for b in range(adj.shape[0]):
        assert (adj[b, : int(lengths[b]) + 1].sum(-2) == 2).all()


def test_stored_graph_is_what_the_target_uses():
    """With the stored graphs replaced by other trees the TD loss changes: the update
    reads them (it does not rebuild the graph)."""
    cfg = C.load_config(None, TINY + ["algo.name=sopcg"])
    torch.manual_seed(0)
    algo, batch = tiny_batch(cfg)
    with torch.no_grad():
        for p in algo.net.heads.parameters():
            p.normal_(0.0, 0.5)
    algo.target.load_state_dict(algo.net.state_dict())
    state = algo.state_dict()
    a = algo.update(batch)["loss_q"]
    algo.load_state_dict(state)
    chain = torch.zeros_like(batch.adjacency[0, 0])
    for c in range(chain.shape[1]):
        chain[c, c] = chain[c + 1, c] = True
    other = batch.replace(
        adjacency=torch.where(batch.adjacency.any(-2, keepdim=True), chain, batch.adjacency),
    )
    b = algo.update(other)["loss_q"]
    assert a != pytest.approx(b)


def test_trains_on_tiny_hopp_in_local_mode(tmp_path):
    train_tiny_hopp(tmp_path, "sopcg")


def test_runs_the_relative_overgeneralisation_game(tmp_path):
    play_matrix_game(tmp_path / "tree", "sopcg")
    play_matrix_game(tmp_path / "matching", "sopcg", "algo.sopcg_graph=matching")
