"""DDFG: Dynamic Deep Factor Graphs (the paper's Sections III-IV and appendix B).

Per step: a graph policy samples M factors over the agents (quasi-multinomial, orders up to
Dmax), CP factor heads plus N identity factors give Q_tot, and max-plus picks the joint
action. Q is trained DQN-style (double Q through max-plus on the *stored* next-step graph);
V_tot is TD-trained on the same graphs; the graph policy is trained with PPO on per-factor
GAE advantages of Q_j - V_j. ``graph_policy`` = random | full | none give the ablation, the
DCG-like fixed pairwise graph and pure VDN on the same code.
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Literal

import torch
from torch import Tensor, nn

from ddfg import schedule
from ddfg.algos import register
from ddfg.algos.base import (
    Algorithm,
    RecurrentPolicy,
    epsilon_greedy,
    load_optimizer,
    relative_action_bias,
)
from ddfg.algos.batch import Batch
from ddfg.algos.ops import (
    gae,
    greedy_where,
    greedy_where_bootstrapped,
    masked_mean,
    prev_actions,
    td_loss,
)
from ddfg.algos.settings import MaxPlusSettings
from ddfg.method.coordination import full_pairwise
from ddfg.method.factors import Factors, build_factors, factor_v, group
from ddfg.method.graph_policy import (
    GraphPolicy,
    distinct_share,
    draw_factor_graph,
    draws_log_prob,
    factor_agents,
    factor_entropy,
    mode_sets,
    most_probable_sets,
    top_agents,
    uniform_probs,
)
from ddfg.method.maxplus import max_plus
from ddfg.method.maxplus_paper_code import max_plus_paper_code
from ddfg.method.networks import AgentRNN, FactorHeads, ValueHeads


@dataclass
class DDFGSettings(MaxPlusSettings):
    """DDFG's settings (YAML keys under ``algo``, defaults in deploy/configs/algos/ddfg.yaml)."""

    cp_rank: int = 2
    """K: rank of the CP-decomposed factor heads. Rank 2 lets a pair's table hold "both
    catch: good, one alone: bad", which a(u_i) b(u_j) cannot; with it the paper's plain MSE
    leaves HO-PP's p = -1 plateau (experiments/log.md §11-§13)."""
    explore_bias_std: float = 3.0
    explore_bias_anneal_start: int = 100_000
    explore_bias_anneal_steps: int = 100_000
    graph_policy: Literal["learned", "random", "full", "none"] = "random"
    """learned | random | full (every pair, DCG) | none (identity factors only, VDN)."""
    max_order: int = 3
    """Dmax."""
    n_factors: int | None = None
    """Sampled factors M; null means floor(C(N, Dmax) * factor_fraction)."""
    factor_fraction: float = 0.3
    qtot_scaling: Literal["mean", "sum"] = "mean"
    maxplus_variant: Literal["exact", "paper_code"] = "exact"
    """exact: our max-plus (variable messages first, masked, anytime from the utilities) |
    paper_code: the released code's (``ddfg.method.maxplus_paper_code``: factor messages
    first over all partner actions, anytime from iteration 1; torch: the learner is ~6x
    slower), in the actors, evaluation and the learner's targets alike."""
    hyper_hidden: int = 64
    graph_embed: int = 32
    lr_v: float = 5e-4
    lr_graph: float = 1e-5
    graph_init_gain: float = 0.0
    """Learned graph policy: its logit layer's default init times this; 0 = exactly uniform
    at the start (the paper's code: 0.01, near-uniform and state-dependent)."""
    graph_train_start: int = 0
    """Env steps before the graph policy's first update (the paper's code never trains it
    on HO-PP: a start beyond the budget does the same)."""
    grad_clip_graph: float = 0.5
    gae_lambda: float = 0.97
    ppo_clip: float = 0.2
    ppo_epochs: int = 10
    entropy_coef: float = 0.01
    graph_draws: Literal["replacement", "distinct"] = "replacement"
    """How each factor draws its Dmax agents: with replacement (the paper: orders 1..Dmax,
    the quasi-multinomial) | distinct (without replacement: every factor has min(Dmax,
    alive) agents, so a learned graph chooses whom to group and cannot drift to low orders;
    recipes/learned-graph.yaml): exact set probabilities in both cases."""
    graph_advantage: Literal["value", "marginal"] = "value"
    """What the graph update rewards a sampled factor for: value (the paper: per-factor GAE
    of Q_j at the greedy joint action minus V_j) | marginal (what the factor adds to the
    team's choice, ``marginal_contributions``: Q_tot at the greedy joint action minus Q_tot
    at the one max-plus picks without that factor, standardised over the batch; a factor
    whose agents need no coordination, or that repeats a set another factor already holds,
    changes little and scores about 0; recipes/learned-graph.yaml)."""
    symmetric_pairs: bool = False
    """Order-2 factors as DCG's symmetric payoffs: the mean of the head on (i, j) and on
    (j, i), rank 2K (``FactorHeads(symmetric=True)``); false: the head on the agents in
    ascending index order, rank K."""
    cp_root: bool = True
    """Signed k-th root on each CP slot of an order-k head (payoffs on the utilities'
    scale from the start); false: raw rank-1 products (the code behind the paper's curves)."""
    v_shared_rnn: bool = False
    """V heads read the agent RNN states undetached, and Q + V losses step one optimiser
    under one clip (grad_clip_q): V's TD gradients shape the shared features (the code
    behind the paper's curves). false: V trains on detached states, its own optimiser."""
    td_over_weight: float = 1.0
    """Weight of the squared TD error where Q_tot lies above its target (1: plain MSE, the
    paper's loss, the default). Below 1 the Q loss is optimistic, as in hysteretic Q-learning: the
    failures of a miscoordinated joint action pull its value down slower than its successes
    lift it, so Q_tot fits an upper expectile of the returns (tau = 1 / (1 + w); 0.1: about
    the 0.91-expectile). What took DDFG at CP rank 1 off HO-PP's p = -1 plateau (log §4).
    Above 1 (up to 10) it is pessimistic, a lower expectile: against the overestimation that
    the max over joint actions in the target builds up (experiments/log.md §4.8)."""
    td_over_weight_finish: float | None = None
    """Anneal td_over_weight linearly to this value (null: keep it constant) over
    td_over_anneal_steps env steps from td_over_anneal_start: optimism to find the joint
    catches, then (at 1) the paper's unbiased loss, which stops paying for failed attempts
    (experiments/log.md §4.1)."""
    td_over_anneal_start: int = 300_000
    td_over_anneal_steps: int = 700_000
    td_over_late_weight: float | None = None
    """From td_over_late_start on, td_over_weight is this (null: the anneal's finish holds):
    above 1, a pessimistic loss against the overestimation that builds up late on the
    released code's HO-PP rules and shows as reckless catching (experiments/log.md §4.8)."""
    td_over_late_start: int = 1_000_000
    overlap_graph_update: bool = True
    """Run each round's graph-policy update in a second thread beside its Q steps, on a
    copy of the Q network taken at the round's start (false: after the Q steps, on the
    updated network)."""

    def factor_count(self, n_agents: int) -> int:
        """M: the configured count, or floor(C(N, Dmax) * fraction) (25 for N=9, Dmax=3)."""
        if self.n_factors is not None:
            return self.n_factors
        return max(1, int(math.comb(n_agents, self.max_order) * self.factor_fraction))

    def validate(self) -> None:
        super().validate()
        self.need(1 <= self.max_order <= 4, "max_order", "Dmax must be in 1..4")
        M = self.n_factors
        self.need(M is None or M >= 1, "n_factors", "must be >= 1 or null")
        self.need(self.factor_fraction > 0, "factor_fraction", "must be > 0")
        self.need(self.graph_init_gain >= 0, "graph_init_gain", "must be >= 0")
        self.need(self.graph_train_start >= 0, "graph_train_start", "must be >= 0")
        self.need(0 <= self.gae_lambda <= 1, "gae_lambda", "must be in [0, 1]")
        for k in ("lr_v", "lr_graph"):
            self.need(getattr(self, k) > 0, k, "learning rates must be > 0")
        self.need(0 < self.td_over_weight <= 10, "td_over_weight", "must be in (0, 10]")
        finish = self.td_over_weight_finish
        ok = finish is None or 0 < finish <= 10
        self.need(ok, "td_over_weight_finish", "must be null or in (0, 10]")
        self.need(self.td_over_anneal_start >= 0, "td_over_anneal_start", "must be >= 0")
        self.need(self.td_over_anneal_steps >= 0, "td_over_anneal_steps", "must be >= 0")
        late = self.td_over_late_weight
        ok = late is None or 0 < late <= 10
        self.need(ok, "td_over_late_weight", "must be null or in (0, 10]")
        self.need(self.td_over_late_start >= 0, "td_over_late_start", "must be >= 0")


class DDFGPolicy(RecurrentPolicy):
    """Inference-time DDFG: RNN, factor heads, graph policy, max-plus."""

    def __init__(self, cfg, spec):
        super().__init__()
        a = cfg.algo
        N = spec.n_agents
        self.max_order, self.scaling, self.kind = a.max_order, a.qtot_scaling, a.graph_policy
        self.iterations, self.damping = a.maxplus_iterations, a.maxplus_damping
        self.maxplus_variant = a.maxplus_variant
        self.eval_graph = cfg.eval.graph
        self.draws = a.graph_draws  # (config validation refuses it with most_probable / mode)
        self.rnn = AgentRNN.of(a, spec)
        max_order = 2 if self.kind == "full" else (1 if self.kind == "none" else a.max_order)
        self.max_order = max_order
        self.heads = FactorHeads(
            a.hidden_dim,
            spec.n_actions,
            max_order,
            a.cp_rank,
            root=a.cp_root,
            symmetric=a.symmetric_pairs,
        )
        if self.kind == "full":
            self.register_buffer("fixed_adj", full_pairwise(N), persistent=False)
            self.n_factors = self.fixed_adj.shape[1]
        elif self.kind == "none":
            self.n_factors = 0
        else:
            self.n_factors = a.factor_count(N)
        # evaluation's uniform draws (eval.factor_fraction: denser than training's M, or M)
        ff = cfg.eval.factor_fraction
        self.eval_factors = self.n_factors
        if ff is not None and self.kind == "random":
            self.eval_factors = replace(a, n_factors=None, factor_fraction=ff).factor_count(N)
        self.graph = None
        if self.kind in ("learned", "random"):
            self.graph = GraphPolicy(
                N,
                self.n_factors,
                a.hidden_dim,
                spec.state_dim,
                hyper_hidden=a.hyper_hidden,
                embed_dim=a.graph_embed,
                kind=self.kind,
                init_gain=a.graph_init_gain,
                agent_features=spec.agent_state_features,
            )

    def adjacency_columns(self, greedy_graph: bool) -> int:
        return self.eval_factors if greedy_graph else self.n_factors

    def initial_state(self, batch: int) -> Tensor:
        return self.rnn.initial_state(batch)

    def graph_probs(self, h: Tensor, state: Tensor, alive: Tensor) -> Tensor:
        """probs [G, N, M] of the learned/random graph policy; h [G, N, H], state [G, S]
        (its last N x F entries are the agents' own features when the env has them); the
        hypernetwork is conditioned on the global state (the paper)."""
        return self.graph(h.detach(), state.float(), alive, self._agent_x(h, state))

    def _agent_x(self, h: Tensor, state: Tensor) -> Tensor | None:
        """The agents' own features [G, N, F]: the state's last N x F entries (or None)."""
        F = self.graph.agent_features
        if not F:
            return None
        return state[:, state.shape[1] - h.shape[1] * F :].reshape(*h.shape[:2], F).float()

    def sample_graph(
        self,
        h: Tensor,
        state: Tensor,
        alive: Tensor,
        *,
        greedy: bool,
        generator: torch.Generator | None = None,
    ) -> tuple[Tensor, Tensor]:
        """-> adjacency Bool[G, N, M], logp [G, M]."""
        G, N = h.shape[:2]
        if self.graph is None:
            adj = (
                self.fixed_adj if self.kind == "full" else torch.zeros(N, 0, dtype=torch.bool)
            ).expand(G, -1, -1)
            return adj, torch.zeros(G, adj.shape[-1])
        if greedy and (self.eval_graph == "uniform" or self.eval_factors != self.n_factors):
            # the same Q under a uniform graph: what the learned graph adds, at one checkpoint;
            # or the uniform policy's evaluation draws, eval_factors of them
            probs = uniform_probs(alive, self.eval_factors)
        else:
            probs = self.graph_probs(h, state, alive)
        if greedy and self.eval_graph == "most_probable":
            adj = most_probable_sets(probs, self.max_order)
        elif greedy and self.eval_graph == "mode":
            adj = mode_sets(probs, self.max_order)
        elif greedy and self.eval_graph == "topk":
            adj = top_agents(probs, self.max_order, generator=generator)
        else:
            adj = draw_factor_graph(probs, self.max_order, self.draws, generator)
        return adj, draws_log_prob(probs, adj, self.max_order, self.draws)

    def factors(self, h: Tensor, adjacency: Tensor, heads: FactorHeads | None = None) -> Factors:
        return build_factors(
            heads or self.heads, h, adjacency, max_order=self.max_order, scaling=self.scaling
        )

    def greedy(self, f: Factors, avail: Tensor, *, bias: Tensor | None = None) -> Tensor:
        """Joint actions by max-plus (``maxplus_variant``, the same rule for the actors',
        evaluation's and the learner's choices); ``bias`` [B, A]: exploration's per-episode
        action bias (``relative_action_bias``)."""
        graph = f.graph(avail)
        if bias is not None:
            graph = replace(
                graph, unary=graph.unary + relative_action_bias(graph.unary, avail, bias)
            )
        if self.maxplus_variant == "paper_code":
            actions, _ = max_plus_paper_code(graph, iterations=self.iterations)
            return actions
        actions, _ = max_plus(graph, iterations=self.iterations, damping=self.damping)
        return actions

    def decide(self, h, state, avail, alive, *, epsilon, greedy_graph, generator, action_bias=None):
        adj, logp = self.sample_graph(h, state, alive, greedy=greedy_graph, generator=generator)
        actions = self.greedy(self.factors(h, adj), avail, bias=action_bias)
        return epsilon_greedy(actions, avail, epsilon, generator), adj, logp


# --- DDFG's losses: pure functions (no optimiser, no state); DDFG.update composes them ---


def q_loss(
    f: Factors, f_target: Factors, batch: Batch, u_next: Tensor, *, gamma: float, over_weight: float
) -> tuple[Tensor, Tensor]:
    """The TD loss of Q_tot at the taken actions (``td_loss``: weight ``over_weight`` where
    Q_tot lies above its target) -> (loss, Q_tot [B, T]).

    ``f``: the online factors of every step [G = B (T+1)] on the stored graph (with grad);
    ``f_target``: the target net's on the same graph; ``u_next`` Long[G, N]: the joint
    action each target bootstraps from (double Q: the online net's choice). Target:
    r_t + gamma (1 - terminated_t) Q_target(t+1, u_next[t+1]), detached."""
    B, T1, N = batch.obs.shape[:3]
    T = T1 - 1
    taken = torch.cat([batch.actions, batch.actions.new_zeros(B, 1, N)], 1).reshape(B * T1, N)
    q = f.value_at(taken).reshape(B, T1)[:, :T]
    with torch.no_grad():
        q_next = f_target.value_at(u_next).reshape(B, T1)[:, 1:]
        y = batch.rewards + gamma * (1.0 - batch.terminated.float()) * q_next
    return td_loss(q, y, batch.mask.float(), over_weight), q


def v_loss(
    vheads: ValueHeads,
    target_v: ValueHeads,
    h: Tensor,
    h_target: Tensor,
    f: Factors,
    groups,
    batch: Batch,
    *,
    gamma: float,
) -> Tensor:
    """The masked squared TD error of V_tot = sum of the per-factor V heads on the stored
    graph: h, h_target [G, N, H] (h with or without grad: the caller decides whether V's
    gradients reach the RNN)."""
    B, T1 = batch.obs.shape[:2]
    T = T1 - 1
    with torch.no_grad():
        v_next, _ = factor_v(target_v, h_target, groups, f.n_factors, f.scale)
        cont = 1.0 - batch.terminated.float()
        y_v = batch.rewards + gamma * cont * v_next.reshape(B, T1)[:, 1:]
    v, _ = factor_v(vheads, h, groups, f.n_factors, f.scale)
    return masked_mean((v.reshape(B, T1)[:, :T] - y_v).pow(2), batch.mask.float())


def factor_advantages(q_j: Tensor, v_j: Tensor, mask: Tensor, discount: float) -> Tensor:
    """Standardised per-factor GAE: q_j, v_j [B, T, M] (factor j's Q at the greedy joint
    action and its V), mask [B, T] -> advantages [B, T, M] with mean 0 and std 1 over
    the valid steps (``discount`` = gamma * lambda)."""
    adv = gae(q_j - v_j, mask, discount)
    valid = mask.unsqueeze(-1).expand_as(adv)
    adv = adv - masked_mean(adv, valid)
    std = (masked_mean(adv.pow(2), valid)).sqrt()
    return adv / (std + 1e-8)


@torch.no_grad()
def marginal_contributions(f: Factors, greedy, avail: Tensor) -> Tensor:
    """Each sampled factor's leave-one-out contribution to the greedy joint action:
    f: the factors of G graphs with M sampled factors, ``greedy(f, avail) -> Long[G, N]``
    (max-plus), avail Bool[G, N, A] -> [G, M] = Q_tot(u*) - Q_tot(u*_-j), where u* is
    the greedy joint action of the whole graph and u*_-j that of the graph without factor
    j, both scored by the whole graph's Q_tot. It equals factor j's own gain from moving
    the choice to u* minus what the other factors lose by it, so it is 0 where the factor
    does not change the choice (agents that need no coordination, mostly a repeated set)
    and positive where the choice follows it (>= 0 up to max-plus's approximation).
    Costs M more max-plus runs per graph."""
    G, M = avail.shape[0], f.n_factors
    u = greedy(f, avail)
    u_loo = greedy(f.leave_one_out(), avail.repeat_interleave(M, 0))
    whole = f.rows(torch.arange(G, device=avail.device).repeat_interleave(M))
    return f.value_at(u).unsqueeze(-1) - whole.value_at(u_loo).reshape(G, M)


def acted_steps(batch: Batch) -> Tensor:
    """Bool[B * (T+1)]: the steps an action was taken at (t < T within the episode), as
    rows of the flattened [B, T+1] steps that factors and hidden states are built on."""
    B, T1 = batch.obs.shape[:2]
    acted = torch.zeros(B, T1, dtype=torch.bool, device=batch.mask.device)
    acted[:, : T1 - 1] = batch.mask.bool()
    return acted.reshape(-1)


def standardised(x: Tensor, mask: Tensor) -> Tensor:
    """x [B, T, M], mask [B, T] -> x centred on its mean and divided by its std over the
    valid steps' factors (0 where the std is 0)."""
    valid = mask.unsqueeze(-1).expand_as(x)
    x = x - masked_mean(x, valid)
    return x / (masked_mean(x.pow(2), valid).sqrt() + 1e-8)


def graph_loss(
    probs: Tensor,
    adjacency: Tensor,
    old_logp: Tensor,
    adv: Tensor,
    *,
    max_order: int,
    clip: float,
    entropy_coef: float,
    draws: str = "replacement",
    members: Tensor | None = None,
) -> tuple[Tensor, dict[str, Tensor]]:
    """PPO's clipped objective on the exact set-probability ratio of each sampled factor,
    minus an entropy bonus -> (loss, {"pg", "entropy", "ratio_dev"} detached), all means
    over the R given steps and their M factors.

    probs [R, N, M] (the graph policy now), adjacency Bool[R, N, M] (sampled), old_logp
    [R, M] (at sampling), adv [R, M]: the valid (acted-on) steps only, so that no epoch
    spends the hypernetwork on padding. ``members``: ``factor_agents(adjacency, Dmax)``,
    the same for every epoch."""
    logp = draws_log_prob(probs, adjacency, max_order, draws, members=members)
    ratio = torch.exp(logp - old_logp)
    clipped = ratio.clamp(1 - clip, 1 + clip)
    pg = -torch.min(ratio * adv, clipped * adv).mean()
    ent = factor_entropy(probs).mean()
    stats = {
        "pg": pg.detach(),
        "entropy": ent.detach(),
        "ratio_dev": (ratio.detach() - 1).abs().mean(),
    }
    return pg - entropy_coef * ent, stats


@register("ddfg", settings=DDFGSettings)
class DDFG(Algorithm):
    uses_graph_buffer = True
    supports_action_bias = True
    devices = ("cpu", "cuda")  # on cuda: the torch max-plus, dense tables built by torch
    policy_cls = DDFGPolicy

    def __init__(self, cfg, spec):
        super().__init__(cfg, spec)
        a = cfg.algo
        self.net = self.policy_cls(cfg, spec)
        self.vheads = ValueHeads(a.hidden_dim, self.net.max_order)
        self.target = copy.deepcopy(self.net)
        self.target_v = copy.deepcopy(self.vheads)
        for p in itertools.chain(self.target.parameters(), self.target_v.parameters()):
            p.requires_grad_(False)
        q_params = list(self.net.rnn.parameters()) + list(self.net.heads.parameters())
        self.v_shared = a.v_shared_rnn
        if self.v_shared:  # one optimiser (each part at its lr), one clip over both
            v_params = list(self.vheads.parameters())
            self.q_opt = torch.optim.Adam(
                [{"params": q_params, "lr": a.lr_q}, {"params": v_params, "lr": a.lr_v}],
                eps=a.adam_eps,
            )
            self.v_opt = None
            q_params = q_params + v_params
        else:
            self.q_opt = torch.optim.Adam(q_params, lr=a.lr_q, eps=a.adam_eps)
            self.v_opt = torch.optim.Adam(self.vheads.parameters(), lr=a.lr_v, eps=a.adam_eps)
        self.g_opt = None
        if self.net.graph is not None and self.net.kind == "learned":
            params = self.net.graph.parameters()
            self.g_opt = torch.optim.Adam(params, lr=a.lr_graph, eps=a.adam_eps)
        self.uses_graph_buffer = self.g_opt is not None
        self._q_params = q_params
        self.last_target_update = 0

    def on_episodes(self, total_episodes: int) -> None:
        if self.target_copy_due(total_episodes):
            self.target.load_state_dict(self.net.state_dict())
            self.target_v.load_state_dict(self.vheads.state_dict())

    def _factors(self, rnn, heads, batch: Batch, groups=None):
        """(h [G, N, H], groups, factors) of ``rnn``/``heads`` on the stored graphs."""
        B, T1, N = batch.obs.shape[:3]
        h = rnn(batch.obs, prev_actions(batch.actions)).reshape(B * T1, N, -1)
        adj = batch.adjacency.reshape(B * T1, N, -1)
        groups = group(adj, self.net.max_order) if groups is None else groups
        f = build_factors(
            heads, h, adj, max_order=self.net.max_order, scaling=self.net.scaling, groups=groups
        )
        return h, groups, f

    def update(
        self, batch: Batch, schedules: Mapping[str, float] | None = None
    ) -> dict[str, float]:
        """One Q and V step on Q-replay episodes; ``schedules``: the learner's
        ``ddfg.schedule.learner_values`` now (default: those at env step 0)."""
        a = self.cfg.algo
        schedules = schedule.learner_values(a, 0) if schedules is None else schedules
        B, T1, N = batch.obs.shape[:3]
        h, groups, f = self._factors(self.net.rnn, self.net.heads, batch)
        # Double Q: the online net's max-plus on the stored graph, scored by the target net,
        # only on the steps a target bootstraps from (never step 0 or the padding); the
        # other rows keep action 0, which only padded (masked) targets read.
        avail = batch.avail.reshape(B * T1, N, -1)
        u_next = greedy_where_bootstrapped(self.net.greedy, f, avail, batch.mask.float())
        with torch.no_grad():
            h_t, _, f_t = self._factors(self.target.rnn, self.target.heads, batch, groups)
        w_over = schedules["td_over_weight"]  # < 1: optimistic, overestimates weigh less
        loss_q, q = q_loss(f, f_t, batch, u_next, gamma=a.gamma, over_weight=w_over)
        h_v = h if self.v_shared else h.detach()  # shared: V's gradients reach the RNN
        loss_v = v_loss(self.vheads, self.target_v, h_v, h_t, f, groups, batch, gamma=a.gamma)
        self.q_opt.zero_grad(set_to_none=True)
        if self.v_shared:
            (loss_q + loss_v).backward()
        else:
            loss_q.backward()
        gn = nn.utils.clip_grad_norm_(self._q_params, a.grad_clip_q)
        self.q_opt.step()
        if not self.v_shared:
            self.v_opt.zero_grad(set_to_none=True)
            loss_v.backward()
            self.v_opt.step()
        return {
            "loss_q": loss_q.item(),
            "loss_v": loss_v.item(),
            "grad_norm_q": float(gn),
            "q_taken_mean": masked_mean(q.detach(), batch.mask.float()).item(),
            "td_over_weight": w_over,
        }

    def graph_active(self, env_steps: int) -> bool:
        return self.g_opt is not None and env_steps >= self.cfg.algo.graph_train_start

    @property
    def concurrent_graph_job(self) -> bool:
        return self.g_opt is not None and self.cfg.algo.overlap_graph_update

    def graph_job(self, batch: Batch):
        """With ``algo.overlap_graph_update``: the graph update on a copy of the Q network
        and V heads taken now (the round's start), so it can run beside the Q steps, which
        then never race it; the graph policy's own parameters are only trained here."""
        if not self.concurrent_graph_job:
            return super().graph_job(batch)
        q_nets = copy.deepcopy((self.net.rnn, self.net.heads, self.vheads))
        return lambda: self.graph_update(batch, q_nets=q_nets)

    @torch.no_grad()
    def factor_values(self, batch: Batch, q_nets=None) -> tuple[Tensor, Tensor, Tensor]:
        """What the graph update scores the stored graphs with: (h [B*(T+1), N, H], q_j,
        v_j [B, T, M]): each sampled factor's Q at the greedy joint action and its V
        (q_j at padded steps, which GAE never reads, is taken at action 0).
        ``q_nets``: (rnn, factor heads, V heads); default the live ones."""
        rnn, heads, vheads = q_nets or (self.net.rnn, self.net.heads, self.vheads)
        B, T1, N = batch.obs.shape[:3]
        M = batch.adjacency.shape[-1]
        h, groups, f = self._factors(rnn, heads, batch)
        # max-plus on the acted-on steps only (steps t < T within the episode)
        acted = acted_steps(batch)
        u = greedy_where(self.net.greedy, f, batch.avail.reshape(B * T1, N, -1), acted)
        q_j = f.per_factor_at(u)
        _, v_j = factor_v(vheads, h, groups, M, f.scale)
        q_j, v_j = (x.reshape(B, T1, M)[:, : T1 - 1] for x in (q_j, v_j))
        return h, q_j, v_j

    @torch.no_grad()
    def _marginal_scores(self, f: Factors, batch: Batch) -> Tensor:
        """What ``graph_advantage=marginal`` pays each stored factor, before standardising:
        f the factors of the B*(T+1) stored graphs -> [B*(T+1), M] (0 at the steps not
        acted on)."""
        B, T1, N = batch.obs.shape[:3]
        M = batch.adjacency.shape[-1]
        rows = acted_steps(batch).nonzero().squeeze(1)
        fr, avail = f.rows(rows), batch.avail.reshape(B * T1, N, -1)[rows]
        out = torch.zeros(B * T1, M, dtype=f.unary_cp.dtype, device=f.unary_cp.device)
        out[rows] = marginal_contributions(fr, self.net.greedy, avail)
        return out

    def graph_update(self, batch: Batch, q_nets=None) -> dict[str, float]:
        """PPO on the exact set-probability ratio with standardised per-factor GAE.
        ``q_nets``: (rnn, factor heads, V heads) to compute the advantages with; default
        the live ones."""
        if self.g_opt is None:
            return {}
        a = self.cfg.algo
        B, T1, N = batch.obs.shape[:3]
        T = T1 - 1
        mask = batch.mask.float()
        if a.graph_advantage == "value":
            h, q_j, v_j = self.factor_values(batch, q_nets)
            with torch.no_grad():
                adv = factor_advantages(q_j, v_j, mask, a.gamma * a.gae_lambda)
        else:  # marginal
            rnn, heads, _ = q_nets or (self.net.rnn, self.net.heads, self.vheads)
            with torch.no_grad():
                h, _, f = self._factors(rnn, heads, batch)
                scores = self._marginal_scores(f, batch)
                adv = standardised(scores.reshape(B, T1, -1)[:, :T], mask)
        with torch.no_grad():
            # the valid steps as rows, once: the epochs never touch padding or step T
            valid = batch.mask.bool()  # [B, T]
            h = h.reshape(B, T1, N, -1)[:, :T][valid]
            state, alive = batch.state[:, :T][valid], batch.alive[:, :T][valid]
            adj = batch.adjacency[:, :T][valid]
            old, adv = batch.graph_logp[:, :T][valid], adv[valid]
            members = factor_agents(adj, min(self.net.max_order, N))
        stats = {}
        distinct = distinct_share(adj)
        for _ in range(a.ppo_epochs):
            probs = self.net.graph_probs(h, state, alive)
            loss, parts = graph_loss(
                probs,
                adj,
                old,
                adv,
                max_order=self.net.max_order,
                clip=a.ppo_clip,
                entropy_coef=a.entropy_coef,
                draws=a.graph_draws,
                members=members,
            )
            self.g_opt.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(self.net.graph.parameters(), a.grad_clip_graph)
            self.g_opt.step()
            stats = {
                "loss_graph": parts["pg"].item(),
                "graph_entropy": parts["entropy"].item(),
                "graph_ratio_dev": parts["ratio_dev"].item(),
            }
        stats["graph_entropy_coef"] = a.entropy_coef
        stats["graph_distinct"] = distinct
        return stats

    def state_dict(self) -> dict:
        out = {
            "net": self.net.state_dict(),
            "vheads": self.vheads.state_dict(),
            "target": self.target.state_dict(),
            "target_v": self.target_v.state_dict(),
            "q_opt": self.q_opt.state_dict(),
            "last_target_update": self.last_target_update,
        }
        if self.v_opt is not None:
            out["v_opt"] = self.v_opt.state_dict()
        if self.g_opt is not None:
            out["g_opt"] = self.g_opt.state_dict()
        return out

    def load_state_dict(self, state: dict) -> None:
        self.net.load_state_dict(state["net"])
        self.vheads.load_state_dict(state["vheads"])
        self.target.load_state_dict(state["target"])
        self.target_v.load_state_dict(state["target_v"])
        load_optimizer(self.q_opt, state["q_opt"])
        if self.v_opt is not None:
            load_optimizer(self.v_opt, state["v_opt"])
        if self.g_opt is not None:
            load_optimizer(self.g_opt, state["g_opt"])
        self.last_target_update = int(state["last_target_update"])
