"""DDFG end to end on small problems: relative overgeneralisation, losses going down."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from ddfg import config as C
from ddfg import schedule
from ddfg.algos.ops import prev_actions
from ddfg.method.graph_policy import draw_factor_graph
from ddfg.records import read_jsonl
from launch.local import train_local
from tests.algos.helpers import LOCAL_HOPP, TINY, greedy_joint_action, matrix_game, tiny_batch

# the default's plain MSE, epsilon-greedy only: the claim is about the factors, and a
# per-episode action bias can lead even additive Q to the optimum
RO_GAME = matrix_game(
    2000, 1500, "algo.n_factors=2", "eval.graph=mode", "run.seed=0", "algo.explore_bias_std=0"
)


@pytest.mark.slow
def test_relative_overgeneralisation_needs_a_third_order_factor(tmp_path):
    """The optimum (all three agents pick 0) needs one factor over all three agents: DDFG
    with Dmax 3 finds it; the same code without sampled factors (VDN) settles for 'safe'.
    (The uniform graph: the learned one finds it too, docs/baselines.md, at 4x the time.)"""
    results = {}
    for gp in ("random", "none"):
        cfg = C.load_config(None, RO_GAME + [f"algo.graph_policy={gp}", f"run.dir={tmp_path / gp}"])
        results[gp] = train_local(cfg)["test_return_mean"]
    assert results["random"] == pytest.approx(5.0)
    assert greedy_joint_action(tmp_path / "random") == (0, 0, 0)
    assert results["none"] < 5.0
    assert greedy_joint_action(tmp_path / "none") != (0, 0, 0)


TINY_HOPP = [*TINY, "algo.n_factors=3", "algo.graph_policy=learned"]


def test_update_on_a_fixed_batch_reduces_q_and_v_losses():
    cfg = C.load_config(None, TINY_HOPP)
    torch.manual_seed(0)
    algo, batch = tiny_batch(cfg, store_logp=True)
    first = algo.update(batch)
    for _ in range(60):
        last = algo.update(batch)
    assert last["loss_q"] < 0.5 * first["loss_q"]
    assert last["loss_v"] < 0.8 * first["loss_v"]
    assert np.isfinite(last["grad_norm_q"])


@pytest.mark.parametrize("draws", ["replacement", "distinct"])
@pytest.mark.parametrize("advantage", ["value", "marginal"])
def test_graph_update_improves_the_ppo_objective(draws, advantage):
    cfg = C.load_config(
        None,
        TINY_HOPP
        + ["algo.lr_graph=0.001", f"algo.graph_draws={draws}"]
        + [f"algo.graph_advantage={advantage}"],
    )
    torch.manual_seed(0)
    algo, batch = tiny_batch(cfg, store_logp=True)
    orders = batch.adjacency[:, :-1].sum(-2)[batch.mask.bool()]
    if draws != "replacement":  # every stored factor holds Dmax distinct agents
        assert (orders == cfg.algo.max_order).all()
    else:
        assert (orders < cfg.algo.max_order).any()
    before = [p.detach().clone() for p in algo.net.graph.parameters()]
    s1 = algo.graph_update(batch)
    s2 = algo.graph_update(batch)
    # after a round of PPO epochs on the same data the clipped surrogate is lower
    assert s2["loss_graph"] < s1["loss_graph"]
    moved = [not torch.equal(a, b) for a, b in zip(before, algo.net.graph.parameters())]
    assert any(moved)


@pytest.mark.parametrize("graph", ["most_probable", "mode"])
def test_distinct_draws_refuse_an_evaluation_graph_of_the_other_law(graph):
    with pytest.raises(C.ConfigError, match="eval.graph.*graph_draws"):
        C.load_config(None, TINY_HOPP + ["algo.graph_draws=distinct", f"eval.graph={graph}"])


@pytest.mark.parametrize("draws", ["replacement", "distinct"])
def test_eval_graph_uniform_ignores_a_peaked_learned_policy(draws):
    """``eval.graph=uniform``: the evaluation graph of a trained learned policy is drawn
    uniformly over the alive agents, as ``graph_policy=random`` would; ``sample`` follows
    the policy. A policy peaked on agent 3 puts it in nearly every factor; uniform does not."""
    from ddfg.algos import build
    from ddfg.envs.registry import env_spec

    nets = {}
    for graph in ("sample", "uniform"):
        cfg = C.load_config(None, TINY_HOPP + [f"eval.graph={graph}", f"algo.graph_draws={draws}"])
        nets[graph] = build(cfg, env_spec(cfg)).net
    nets["uniform"].load_state_dict(nets["sample"].state_dict())
    G, N, M, H = 400, cfg.env.n_agents, nets["sample"].n_factors, cfg.algo.hidden_dim
    h = torch.zeros(G, N, H)
    h[:, 3] = 1.0  # only agent 3's hidden state is non-zero ...
    with torch.no_grad():  # ... and a large output layer turns it into a peak on agent 3
        graph = nets["sample"].graph
        graph.action.weight.fill_(5.0)
        nets["uniform"].graph.load_state_dict(graph.state_dict())
    state = torch.randn(G, env_spec(cfg).state_dim)
    alive = torch.ones(G, N, dtype=torch.bool)
    alive[G // 2 :, 0] = False  # agent 0 is dead in the second half of the envs
    share = {}
    for graph, net in nets.items():
        torch.manual_seed(1)
        adj, logp = net.sample_graph(h, state, alive, greedy=True)
        assert adj.shape == (G, N, M) and torch.isfinite(logp).all()
        assert not adj[G // 2 :, 0].any()  # never a dead agent
        share[graph] = adj[: G // 2].float().mean((0, 2))  # how often each agent is in a factor
    assert share["sample"][3] > 0.95
    # uniform: every agent equally often, agent 3 no more than the others
    assert (share["uniform"] - share["uniform"].mean()).abs().max() < 0.05
    assert share["uniform"][3] < 0.8
    # training's draws (greedy=False) still follow the policy under eval.graph=uniform
    adj, _ = nets["uniform"].sample_graph(h, state, alive, greedy=False)
    assert adj[:, 3].float().mean() > 0.95


@pytest.mark.parametrize("kind", ["random", "full", "none"])
def test_fixed_graph_policies_have_no_graph_training(kind):
    cfg = C.load_config(None, TINY_HOPP + [f"algo.graph_policy={kind}"])
    algo, batch = tiny_batch(cfg, store_logp=True)
    assert algo.graph_update(batch) == {}
    assert algo.update(batch)["loss_q"] > 0
    if kind == "full":
        assert algo.n_factors == 6  # C(4, 2) pairs
    if kind == "none":
        assert algo.n_factors == 0


def test_v_shared_rnn_lets_the_v_loss_train_the_rnn_and_the_default_does_not():
    """With ``algo.v_shared_rnn`` (the code behind the paper's curves) V's TD gradient
    reaches the agent RNN; by default it does not. Zeroed factor heads give Q no gradient
    into the RNN, so the RNN moves only where V's gradient flows into it."""
    moved = {}
    for shared in (False, True):
        cfg = C.load_config(None, TINY_HOPP + [f"algo.v_shared_rnn={str(shared).lower()}"])
        torch.manual_seed(0)
        algo, batch = tiny_batch(cfg)
        with torch.no_grad():
            for p in algo.net.heads.parameters():
                p.zero_()
        before = [p.detach().clone() for p in algo.net.rnn.parameters()]
        stats = algo.update(batch)
        assert stats["loss_v"] > 0
        moved[shared] = any(
            not torch.equal(a, b) for a, b in zip(before, algo.net.rnn.parameters())
        )
        assert (algo.v_opt is None) == shared  # shared: one optimiser for Q and V
    assert moved == {False: False, True: True}


def test_cp_root_off_gives_raw_products():
    """``algo.cp_root=false``: an order-k payoff is the plain product of its k slots (tiny
    at the start: about gain^k), where the rooted head keeps it on one output's scale."""
    from ddfg.method.networks import FactorHeads

    torch.manual_seed(0)
    h = torch.randn(4, 6, 16)
    agents = torch.tensor([[0, 2, 5]]).expand(4, 1, 3)
    raw = FactorHeads(16, 5, 3, root=False)
    rooted = FactorHeads(16, 5, 3, root=True)
    rooted.load_state_dict(raw.state_dict())
    lin = raw.heads[2]
    cat = h.gather(1, agents.reshape(4, 3, 1).expand(4, 3, 16)).reshape(4, 1, 48)
    out = lin(cat).reshape(4, 1, 3, 1, 5)
    assert torch.allclose(raw.cp_of(h, agents), out)
    table_raw = FactorHeads.dense(raw.cp_of(h, agents))
    table_root = FactorHeads.dense(rooted.cp_of(h, agents))
    assert table_raw.abs().max() < 0.1 * table_root.abs().max()


def test_td_over_weight_fits_an_upper_expectile_of_the_same_targets():
    """``algo.td_over_weight < 1``: trained on the same fixed batch with the same (frozen)
    target net, Q_tot ends above the plain-MSE fit, since errors where Q_tot is above its
    target weigh less; 1 is the plain MSE loss; above 1 (pessimistic) it ends below it."""
    batch = None
    taken, first = {}, {}
    for w in (1.0, 0.25, 4.0):
        torch.manual_seed(0)
        cfg = C.load_config(None, [*TINY, "algo.graph_policy=random", f"algo.td_over_weight={w}"])
        algo, b = tiny_batch(cfg)
        batch = b if batch is None else batch  # one batch for both
        first[w] = algo.update(batch)["loss_q"]  # same params, same batch
        for _ in range(60):
            stats = algo.update(batch)
        taken[w] = stats["q_taken_mean"]
        assert np.isfinite(stats["loss_q"])
    assert first[0.25] < first[1.0], first  # the over-target errors count a quarter
    assert taken[0.25] > taken[1.0] > taken[4.0], taken
    for bad in (0, 11):
        with pytest.raises(ValueError, match="algo.td_over_weight"):
            C.load_config(None, [f"algo.td_over_weight={bad}"])


def test_td_over_weight_anneals_by_the_learners_env_steps(tmp_path):
    """``algo.td_over_weight_finish``: the weight moves linearly from td_over_weight to the
    finish over the anneal window, by the env steps the learner has received; once there,
    the Q loss is exactly the loss of a run configured with the finish weight."""
    sched = [
        *TINY,
        "algo.graph_policy=random",
        "algo.td_over_weight=0.1",
        "algo.td_over_weight_finish=1",
        "algo.td_over_anneal_start=1000",
        "algo.td_over_anneal_steps=1000",
    ]
    torch.manual_seed(0)
    algo, batch = tiny_batch(C.load_config(None, sched))
    state = {k: v.clone() for k, v in algo.net.state_dict().items()}
    weights = {}
    for steps in (0, 999, 1500, 2000, 10**6):
        values = schedule.learner_values(algo.cfg.algo, steps)
        weights[steps] = algo.update(batch, values)["td_over_weight"]
        algo.net.load_state_dict(state)
    assert weights[0] == weights[999] == pytest.approx(0.1)
    assert weights[1500] == pytest.approx(0.55)
    assert weights[2000] == weights[10**6] == pytest.approx(1.0)
    algo, _ = tiny_batch(C.load_config(None, sched))
    plain, _ = tiny_batch(
        C.load_config(None, [*TINY, "algo.graph_policy=random", "algo.td_over_weight=1"])
    )
    plain.load_state_dict(algo.state_dict())
    values = schedule.learner_values(algo.cfg.algo, 5000)
    want = plain.update(batch)["loss_q"]
    assert algo.update(batch, values)["loss_q"] == pytest.approx(want, rel=1e-6)
    with pytest.raises(ValueError, match="algo.td_over_weight_finish"):
        C.load_config(None, ["algo.td_over_weight_finish=10.5"])


def test_a_late_td_over_weight_takes_over_from_its_start():
    """``algo.td_over_late_weight``: from td_over_late_start on the weight is the late one
    (here pessimistic, 3), before it the anneal's; the loss is then that of a run configured
    with the late weight throughout."""
    keys = [
        *TINY,
        "algo.graph_policy=random",
        "algo.td_over_weight=0.1",
        "algo.td_over_weight_finish=1",
        "algo.td_over_anneal_start=0",
        "algo.td_over_anneal_steps=1000",
    ]
    torch.manual_seed(0)
    algo, batch = tiny_batch(
        C.load_config(None, [*keys, "algo.td_over_late_weight=3", "algo.td_over_late_start=5000"])
    )
    state = algo.state_dict()
    weights = {}
    for steps in (500, 4999, 5000, 10**6):
        values = schedule.learner_values(algo.cfg.algo, steps)
        weights[steps] = algo.update(batch, values)["td_over_weight"]
        algo.load_state_dict(state)
    assert weights[500] == pytest.approx(0.55)
    assert weights[4999] == pytest.approx(1.0)
    assert weights[5000] == weights[10**6] == pytest.approx(3.0)
    pess, _ = tiny_batch(
        C.load_config(None, [*TINY, "algo.graph_policy=random", "algo.td_over_weight=3"])
    )
    pess.load_state_dict(state)
    values = schedule.learner_values(algo.cfg.algo, 6000)
    want = pess.update(batch)["loss_q"]
    assert algo.update(batch, values)["loss_q"] == pytest.approx(want, rel=1e-6)
    with pytest.raises(ValueError, match="algo.td_over_late_weight"):
        C.load_config(None, ["algo.td_over_late_weight=0"])


def test_a_local_run_logs_the_annealed_weight(tmp_path):
    """The learner hands its env-step count to the algorithm before each round: a local run
    whose anneal ends early logs td_over_weight rising to the finish in metrics.jsonl."""
    cfg = C.load_config(
        None,
        [
            *LOCAL_HOPP,
            "replay.batch_episodes=4",
            "algo.graph_policy=random",
            "algo.td_over_weight=0.2",
            "algo.td_over_weight_finish=0.6",
            "algo.td_over_anneal_start=0",
            "algo.td_over_anneal_steps=2000",
            "run.total_env_steps=3000",
            f"run.dir={tmp_path / 'run'}",
        ],
    )
    train_local(cfg)
    w = [
        r["td_over_weight"]
        for r in read_jsonl(tmp_path / "run" / "metrics.jsonl")
        if "td_over_weight" in r
    ]
    assert w[0] < 0.6 and w[-1] == pytest.approx(0.6), w
    assert w == sorted(w)


@pytest.mark.parametrize("name", ["ddfg", "dcg"])
def test_max_plus_on_the_bootstrap_steps_only_leaves_the_update_unchanged(name, monkeypatch):
    """The learner runs max-plus only where a TD target reads the greedy next action
    (steps 1 .. length): the same batch, with short and padded episodes, gives bit for bit
    the losses and gradient norm of max-plus on every step."""
    from ddfg.algos import ops

    extra = ["algo.graph_policy=random"] if name == "ddfg" else []
    cfg = C.load_config(None, [*TINY, f"algo.name={name}", *extra])
    torch.manual_seed(0)
    algo, batch = tiny_batch(cfg)
    batch.mask[0, 5:] = 0  # episodes of 5 and 12 steps, padded to the batch's T
    batch.mask[1, 12:] = 0
    torch.manual_seed(1)
    ref, _ = tiny_batch(cfg, n=1)
    ref.load_state_dict(algo.state_dict())
    got = algo.update(batch)
    monkeypatch.setattr(
        ops, "bootstrap_steps", lambda m: torch.ones(m.shape[0], m.shape[1] + 1, dtype=bool)
    )
    want = ref.update(batch)
    for k in ("loss_q", "loss_v", "grad_norm_q"):
        if k in want:
            assert got[k] == want[k], (k, got[k], want[k])


def test_graph_update_trains_on_the_acted_on_steps_only(monkeypatch):
    """The PPO epochs run the graph policy on the valid steps t < T as rows (no padding, no
    step T), and their loss is the masked loss over the padded batch."""
    from ddfg.algos.ddfg import graph_loss
    from ddfg.algos.ops import masked_mean
    from ddfg.method.graph_policy import factor_entropy, set_log_prob

    cfg = C.load_config(None, TINY_HOPP + ["algo.lr_graph=0.001", "algo.ppo_epochs=2"])
    torch.manual_seed(0)
    algo, batch = tiny_batch(cfg, store_logp=True)
    batch.mask[0, 5:] = False  # episode 0 ends after 5 steps
    seen = []
    real = algo.net.graph_probs
    monkeypatch.setattr(algo.net, "graph_probs", lambda *a: seen.append(a[0].shape[0]) or real(*a))
    algo.graph_update(batch)
    assert seen == [int(batch.mask.sum())] * 2

    # the row loss equals the masked loss over [B, T] (the same numbers, other layout)
    B, T = batch.mask.shape
    N, M = batch.adjacency.shape[2:]
    probs = torch.softmax(torch.randn(B, T, N, M), dim=2)
    old = torch.randn(B, T, M) - 3.0
    adv = torch.randn(B, T, M)
    adj, mask = batch.adjacency[:, :T], batch.mask.float()
    valid = batch.mask.bool()
    loss, parts = graph_loss(
        probs[valid], adj[valid], old[valid], adv[valid], max_order=3, clip=0.2, entropy_coef=0.1
    )
    logp = set_log_prob(probs.reshape(B * T, N, M), adj.reshape(B * T, N, M), 3).reshape(B, T, M)
    ratio = (logp - old).exp()
    surrogate = torch.min(ratio * adv, ratio.clamp(0.8, 1.2) * adv)
    fmask = mask.unsqueeze(-1).expand_as(adv)
    entropy = masked_mean(factor_entropy(probs.reshape(B * T, N, M)).reshape(B, T), mask)
    want = -masked_mean(surrogate, fmask) - 0.1 * entropy
    torch.testing.assert_close(loss, want)
    torch.testing.assert_close(parts["entropy"], entropy)


def test_marginal_advantage_moves_the_graph_towards_the_set_with_the_joint_payoff():
    """With ``algo.graph_advantage=marginal`` the graph update raises the probability of
    the agents whose factor changes the greedy joint action. The order-2 head is made to
    give agents 0 and 1 (and only them) a joint payoff: a rank-1 table whose slots are
    large where both hidden states carry a marker."""
    cfg = C.load_config(
        None,
        TINY_HOPP
        + ["algo.graph_policy=learned", "algo.lr_graph=0.01", "algo.graph_draws=distinct"]
        + ["algo.max_order=2", "algo.n_factors=3", "algo.graph_advantage=marginal"],
    )
    torch.manual_seed(0)
    algo, batch = tiny_batch(cfg, store_logp=True)
    N = batch.obs.shape[2]
    marker = torch.zeros(N)
    marker[:2] = 1.0

    class Marked(torch.nn.Module):  # the online RNN with a last unit = "agent 0 or 1"
        def __init__(self, rnn):
            super().__init__()
            self.rnn = rnn

        def forward(self, obs, prev):
            h = self.rnn(obs, prev)
            h = h.clone()
            h[..., -1] = marker.to(h.dtype)
            return h

    heads = algo.net.heads
    head, K, A = heads.heads[1], heads.rank, heads.n_actions
    H = head.in_features // 2
    c = torch.zeros(K, A)
    c[:, 0], c[:, 1] = 5.0, -5.0
    with torch.no_grad():  # slot k of a pair = c times the marker of its k-th agent
        head.weight.zero_()
        head.bias.zero_()
        head.weight[: K * A, H - 1] = c.reshape(-1)
        head.weight[K * A :, 2 * H - 1] = c.reshape(-1)
    rnn = Marked(algo.net.rnn)

    def pair_01(probs):  # mean probability mass of agents 0 and 1 per factor
        return float(probs[..., :2, :].sum(-2).mean().detach())

    valid = batch.mask.bool()
    T = batch.mask.shape[1]
    h_all = rnn(batch.obs, prev_actions(batch.actions))[:, :T][valid]
    state, alive = batch.state[:, :T][valid], batch.alive[:, :T][valid]
    probs_before = algo.net.graph_probs(h_all, state, alive).detach()
    before = pair_01(probs_before)
    for _ in range(5):
        algo.graph_update(batch, q_nets=(rnn, algo.net.heads, algo.vheads))
    after = pair_01(algo.net.graph_probs(h_all, state, alive))
    assert before == pytest.approx(0.5)  # uniform over 4 agents
    assert after > before

    def has_pair_01(probs):  # share of drawn graphs with a factor of agents {0, 1}
        g = torch.Generator().manual_seed(1)
        adj = torch.cat([draw_factor_graph(probs, 2, "distinct", generator=g) for _ in range(20)])
        return float((adj[:, 0] & adj[:, 1]).any(-1).float().mean())

    # marginal scores a repeat of the pair ~0 (the first copy already moves the choice),
    # so the update makes one factor of the pair likely rather than every factor
    assert has_pair_01(probs_before) == pytest.approx(1 - (5 / 6) ** 3, abs=0.05)
    # (the value advantage on the same batch: 0.52; marginal: 0.67)
    assert has_pair_01(algo.net.graph_probs(h_all, state, alive).detach()) > 0.6


@pytest.mark.parametrize("threshold", [-1e9, 1e9])
def test_the_late_switch_starts_the_late_loss_at_an_evaluation_and_resumes(tmp_path, threshold):
    """``algo.late_switch_return``: the late TD weight (and the actors' bias stop) begin at
    the first evaluation past explore_bias_anneal_start whose window clears the threshold
    (-1e9: the first one; 1e9: never), recorded as ``late_start`` and kept by a resume."""
    late = ["algo.explore_bias_std=1", "algo.explore_bias_anneal_start=1000"]
    late += ["algo.explore_bias_anneal_steps=1", "algo.td_over_late_weight=3"]
    late += ["algo.td_over_late_start=1000", f"algo.late_switch_return={threshold}"]
    late += ["algo.late_switch_evals=1", "eval.every_env_steps=500"]
    cfg = C.load_config(None, LOCAL_HOPP + late + [f"run.dir={tmp_path}"])
    train_local(cfg)
    lines = read_jsonl(tmp_path / "metrics.jsonl")
    starts = {r["late_start"] for r in lines if "late_start" in r}
    weights = [(r["env_steps"], r["td_over_weight"]) for r in lines if "td_over_weight" in r]
    if threshold > 0:  # never: the fixed td_over_late_start (1000) does not apply either
        assert not starts and all(w != 3.0 for _, w in weights)
        return
    evals = [r["env_steps"] for r in lines if "test_return_mean" in r]
    first = min(s for s in evals if s >= 1000)
    assert starts == {first}  # the first evaluation past the floor, on every line after it
    assert any(w == 3.0 for _, w in weights)
    assert all(w != 3.0 for s, w in weights if s < first)
    # a resume keeps the step: the late weight holds from the first round on
    more = C.load_config(
        None, LOCAL_HOPP + late + [f"run.dir={tmp_path}"] + ["run.total_env_steps=3000"]
    )
    train_local(more, resume=True)
    after = read_jsonl(tmp_path / "metrics.jsonl")[len(lines) :]
    assert {r["late_start"] for r in after if "late_start" in r} == {first}
    assert all(r["td_over_weight"] == 3.0 for r in after if "td_over_weight" in r)


def test_a_loaded_checkpoint_trains_with_the_configs_entropy_weight():
    """A resume or branch with a new ``algo.entropy_coef`` trains with it."""
    keys = TINY_HOPP + ["algo.graph_policy=learned", "algo.n_factors=3"]
    cfg = C.load_config(None, keys)
    torch.manual_seed(0)
    old, batch = tiny_batch(cfg, store_logp=True)
    old.graph_update(batch)
    state = old.state_dict()
    new_cfg = C.load_config(None, keys + ["algo.entropy_coef=0.001"])
    from ddfg.algos import build

    new = build(new_cfg, old.spec)
    new.load_state_dict(state)
    assert new.graph_update(batch)["graph_entropy_coef"] == 0.001


def test_the_graph_policy_reads_each_agents_position_from_the_state():
    """With ``env.state_positions`` the learned graph sees who stands where: DDFG hands the
    graph policy each agent's one-hot row and column from the state (checked against the
    env's own positions), and the probabilities depend on them."""
    from ddfg.algos import build
    from ddfg.envs.registry import env_spec, make_batch_env

    keys = [*TINY, "env.state_positions=true", "algo.graph_policy=learned"]
    cfg = C.load_config(None, [*keys, "algo.graph_init_gain=1", "algo.n_factors=3"])
    spec = env_spec(cfg)
    g, n = cfg.env.grid_size, cfg.env.n_agents
    assert spec.agent_state_features == 2 * g and spec.state_dim == 2 * g * g + n * 2 * g
    net = build(cfg, spec).net
    env = make_batch_env(cfg.env, 2, 0)
    _, state, _ = env.reset()
    pos = torch.as_tensor(env.agent_positions)  # [2, N, 2]
    x = torch.cat([F.one_hot(pos[..., 0], g), F.one_hot(pos[..., 1], g)], -1).float()
    torch.manual_seed(0)
    h = torch.randn(1, 1, cfg.algo.hidden_dim).expand(2, n, -1)  # the agents alike but for x
    state, alive = torch.as_tensor(np.asarray(state)), torch.ones(2, n, dtype=torch.bool)
    probs = net.graph_probs(h, state, alive)
    torch.testing.assert_close(probs, net.graph(h, state.float(), alive, x))
    assert (probs.std(dim=1) > 1e-4).all()  # agents with the same hidden state told apart
    assert not torch.allclose(probs, net.graph(h, state.float(), alive, x.flip(1)))


@pytest.mark.parametrize("draws", ["replacement", "distinct"])
def test_the_log_probs_of_the_actors_are_the_learners(draws):
    """The PPO ratio starts at exactly 1: the log-probability stored with each acted graph
    is the one the graph update recomputes."""
    from ddfg.algos import build
    from ddfg.envs.registry import env_spec
    from tests.algos.helpers import random_batch

    keys = [f"algo.graph_draws={draws}", "algo.ppo_epochs=1", "algo.graph_init_gain=1"]
    cfg = C.load_config(None, TINY_HOPP + keys + ["algo.lr_graph=0.001"])
    torch.manual_seed(0)
    algo = build(cfg, env_spec(cfg))
    batch = random_batch(cfg, algo, 8, store_logp=True)
    assert algo.graph_update(batch)["graph_ratio_dev"] < 1e-5


@pytest.mark.parametrize(
    "extra, why",
    [
        (["algo.qtot_scaling=sum"], "qtot_scaling=mean"),
        (["algo.name=dcg"], "only ddfg reads it"),
        ([], "must be > 0"),
    ],
)
def test_a_denser_evaluation_graph_is_refused_where_it_would_mislead(extra, why):
    ff = "0" if not extra else "1.0"
    with pytest.raises(C.ConfigError, match=f"eval.factor_fraction.*{why}"):
        C.load_config(None, [*extra, f"eval.factor_fraction={ff}"])


@pytest.mark.parametrize(
    "extra, columns",
    [
        (["algo.graph_policy=learned"], 25),  # the policy's own M: its network's outputs
        (["algo.graph_policy=learned", "eval.graph=uniform"], 25),  # the ablation's M
        (["algo.graph_policy=full"], 36),  # every pair, as in training
        (["algo.graph_policy=random", "algo.qtot_scaling=sum", "eval.factor_fraction=null"], 25),
    ],
)
def test_a_denser_evaluation_graph_is_read_where_evaluation_draws_uniformly(extra, columns):
    from ddfg.algos import build
    from ddfg.envs.registry import env_spec

    cfg = C.load_config(None, ["eval.factor_fraction=1.0", *extra])
    net = build(cfg, env_spec(cfg)).net
    assert net.adjacency_columns(True) == columns


def test_a_denser_evaluation_graph_steadies_the_greedy_choice():
    """``eval.factor_fraction``: evaluation draws floor(C(N, Dmax) x f) uniform factors
    (84 at f = 1 for 9 agents) while training keeps M = 25; two draws of the denser graph
    agree on each agent's greedy action more often than two of training's (the noise of
    which factors were drawn averages out)."""
    from ddfg.algos import build
    from ddfg.envs.registry import env_spec

    cfg = C.load_config(None, ["eval.factor_fraction=1.0"])
    torch.manual_seed(0)
    net = build(cfg, env_spec(cfg)).net
    G, N, H = 300, cfg.env.n_agents, cfg.algo.hidden_dim
    assert (net.adjacency_columns(False), net.adjacency_columns(True)) == (25, 84)
    h, state = torch.randn(G, N, H), torch.randn(G, env_spec(cfg).state_dim)
    alive, avail = torch.ones(G, N, dtype=torch.bool), torch.ones(G, N, 6, dtype=torch.bool)

    def agreement(greedy: bool) -> float:
        acts = []
        for seed in (1, 2):
            gen = torch.Generator().manual_seed(seed)
            adj, _ = net.sample_graph(h, state, alive, greedy=greedy, generator=gen)
            assert adj.shape == (G, N, net.adjacency_columns(greedy))
            with torch.no_grad():
                acts.append(net.greedy(net.factors(h, adj), avail))
        return (acts[0] == acts[1]).float().mean().item()

    sparse, dense = agreement(False), agreement(True)
    assert dense > sparse + 0.05, (sparse, dense)


def test_an_evaluation_on_the_denser_graph_plays_whole_episodes():
    from ddfg.algos import build
    from ddfg.envs.registry import env_spec, make_batch_env
    from ddfg.rollout import evaluate_policy

    cfg = C.load_config(None, [*TINY, "eval.factor_fraction=1.0"])
    algo = build(cfg, env_spec(cfg))
    env = make_batch_env(cfg.env, 3, 0)
    out = evaluate_policy(env, algo.make_policy(), 3, seed=0)
    assert np.isfinite(out["test_return_mean"]) and out["test_length_mean"] > 0
