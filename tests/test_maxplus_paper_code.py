"""The released code's max-plus (``algo.maxplus_variant=paper_code``): not an exact
maximiser, by design; these tests pin the behaviours that make it differ from ours."""

from __future__ import annotations

import itertools

import torch

from ddfg.method.maxplus import FactorGraph, evaluate, max_plus
from ddfg.method.maxplus_paper_code import max_plus_paper_code


def _pair_graph(avail=None):
    """Agent 0: action 1 costs 1 on its own; the pair pays 9 for (1, 1), but agent 1 cannot
    take action 1: the best joint action is (0, 0)."""
    unary = torch.tensor([[[0.0, -1.0], [0.0, 0.0]]])
    f0, f1 = torch.tensor([0.1, -3.0]), torch.tensor([0.1, -3.0])
    table = (f0[:, None] * f1[None, :])[None, None]  # [1, 1, 2, 2]
    avail = torch.tensor([[[True, True], [True, False]]]) if avail is None else avail
    return FactorGraph(
        unary=unary, agents={2: torch.tensor([[[0, 1]]])}, tables={2: table}, avail=avail
    )


def test_first_messages_maximise_over_unavailable_partner_actions():
    g = _pair_graph()
    # one iteration: agent 0 hears "9 for action 1" (its partner's unavailable action 1)
    actions, value = max_plus_paper_code(g, iterations=1)
    assert actions.tolist() == [[1, 0]] and value.item() < 0
    # ours masks the partner's action from the first message: the optimum
    exact, _ = max_plus(g, iterations=1)
    assert exact.tolist() == [[0, 0]]
    # with more iterations the anytime choice finds the better joint action
    assert max_plus_paper_code(g, iterations=4)[0].tolist() == [[0, 0]]


def test_actions_are_available_and_value_is_their_joint_value():
    torch.manual_seed(0)
    B, N, A = 16, 5, 4
    unary = torch.randn(B, N, A)
    avail = torch.rand(B, N, A) > 0.3
    avail[..., 0] = True
    agents = torch.stack([torch.randperm(N)[:3] for _ in range(B * 6)]).view(B, 6, 3)
    tables = torch.randn(B, 6, A, A, A)
    g = FactorGraph(
        unary=unary, agents={3: agents.sort(-1).values}, tables={3: tables}, avail=avail
    )
    actions, value = max_plus_paper_code(g, iterations=4)
    assert avail.gather(2, actions.unsqueeze(-1)).all()
    torch.testing.assert_close(value, evaluate(g, actions))
    # never better than the optimum (brute force over the available joint actions)
    for b in range(3):
        best = max(
            evaluate(g, torch.tensor([u] * B))[b].item()
            for u in itertools.product(range(A), repeat=N)
            if all(avail[b, i, u[i]] for i in range(N))
        )
        assert value[b].item() <= best + 1e-4


def test_paper_code_variant_chooses_every_joint_action_with_the_released_rule():
    from ddfg import config as C
    from ddfg.algos.ddfg import DDFGPolicy
    from ddfg.envs.registry import env_spec
    from ddfg.method.graph_policy import sample_factor_graph

    overrides = ["env.grid_size=5", "env.n_agents=6", "env.n_prey=2", "algo.cp_root=false"]
    cfg = C.load_config(None, [*overrides, "algo.maxplus_variant=paper_code"])
    spec = env_spec(cfg)
    torch.manual_seed(0)
    net = DDFGPolicy(cfg, spec)
    with torch.no_grad():  # payoffs of orders 2, 3 far above the utilities (order 1)
        for k, lin in enumerate(net.heads.heads, start=1):
            lin.weight.normal_(std=0.01 if k == 1 else 1.0)
    G, N, A = 64, spec.n_agents, spec.n_actions
    h = torch.randn(G, N, cfg.algo.hidden_dim)
    adj = sample_factor_graph(torch.full((G, N, net.n_factors), 1 / N), 3)
    f = net.factors(h, adj)
    avail = torch.rand(G, N, A) > 0.4
    avail[..., 4] = True
    exact, _ = max_plus(f.graph(avail), iterations=4)
    paper, _ = max_plus_paper_code(f.graph(avail), iterations=4)
    assert not torch.equal(exact, paper)  # the two rules differ on these raw products
    assert torch.equal(net.greedy(f, avail), paper)  # actors, evaluation and targets alike
