"""DCG: Deep Coordination Graphs (Boehmer et al. 2020; the paper's appendix A), and the
pairwise coordination-graph machinery that SOP-CG and CASEC share.

Q(tau, u) = 1/|V| sum_i f^i(u_i) + 1/|E| sum_{ij in E} f^ij(u_i, u_j) on the fixed full
pairwise graph, with symmetric payoffs f^ij = (f^e(u_i, u_j | h_i, h_j) + f^e(u_j, u_i |
h_j, h_i)) / 2 from one shared head, the greedy joint action by max-plus (8 rounds,
anytime). It is DDFG's value side on ``graph_policy=full`` with ``qtot_scaling=mean`` plus
the symmetric payoff head (``FactorHeads(symmetric=True)``): the same RNN, heads, factor
tables and max-plus, so the two agree on the same parameters.

The base classes: ``PairwisePolicy`` holds the RNN and the order-1/order-2 heads; a family
picks the graph of each step (``choose_graph``; it goes out as ``ActOut.adjacency`` and
comes back from replay as ``batch.adjacency``) and the joint-action solver (``greedy``).
``PairwiseCG`` trains it DQN-style: Q at the taken actions on the stored graph, double Q
with the online solver on the *stored* next-step graph scored by the target net.
"""

from __future__ import annotations

import copy

import torch
from torch import Tensor, nn

from ddfg.algos import register
from ddfg.algos.base import Algorithm, RecurrentPolicy, epsilon_greedy, load_optimizer
from ddfg.algos.batch import Batch
from ddfg.algos.ops import greedy_where_bootstrapped, masked_mean, prev_actions
from ddfg.algos.settings import MaxPlusSettings
from ddfg.method.coordination import full_pairwise, pair_index
from ddfg.method.factors import FactorGroup, Factors, build_factors, group
from ddfg.method.maxplus import max_plus
from ddfg.method.networks import AgentRNN, FactorHeads


class PairwisePolicy(RecurrentPolicy):
    """Utilities and symmetric pairwise payoffs over a per-step graph of agent pairs."""

    scaling = "mean"  # Q_tot scaling of build_factors: mean (DCG, CASEC) or sum (SOP-CG)

    def __init__(self, cfg, spec):
        super().__init__()
        a = cfg.algo
        self.n_agents = spec.n_agents
        self.rnn = AgentRNN.of(a, spec)
        self.heads = FactorHeads(a.hidden_dim, spec.n_actions, 2, a.cp_rank, symmetric=True)

    def initial_state(self, batch: int) -> Tensor:
        return self.rnn.initial_state(batch)

    def choose_graph(self, h: Tensor, avail: Tensor) -> Tensor:
        """hidden h [G, N, H], avail Bool[G, N, A] -> adjacency Bool[G, N, M] (pairs)."""
        raise NotImplementedError

    def factors(
        self,
        h: Tensor,
        adjacency: Tensor,
        *,
        heads: FactorHeads | None = None,
        groups: dict[int, FactorGroup] | None = None,
    ) -> Factors:
        return build_factors(
            heads or self.heads, h, adjacency, max_order=2, scaling=self.scaling, groups=groups
        )

    def greedy(self, f: Factors, avail: Tensor) -> Tensor:
        """The family's joint action on the graph of ``f``: Long[G, N]."""
        raise NotImplementedError

    def pair_payoffs(self, h: Tensor, heads: FactorHeads | None = None) -> Tensor:
        """Unscaled symmetric payoff tables of every pair ``[G, P, A, A]`` (``pair_index``
        order; differentiable)."""
        G, N = h.shape[:2]
        pairs = pair_index(N).expand(G, -1, -1)
        return FactorHeads.dense((heads or self.heads).cp_of(h, pairs))

    def decide(self, h, state, avail, alive, *, epsilon, greedy_graph, generator):
        adj = self.choose_graph(h, avail)
        actions = self.greedy(self.factors(h, adj), avail)
        return epsilon_greedy(actions, avail, epsilon, generator), adj, None


class PairwiseCG(Algorithm):
    """The learner's side of a pairwise coordination graph: DQN with double Q through the
    family's solver on the stored next-step graph, hard target copies."""

    policy_cls: type[PairwisePolicy]  # each solver's own (DCG, CASEC, SOPCG)

    def __init__(self, cfg, spec):
        super().__init__(cfg, spec)
        a = cfg.algo
        self.net = self.policy_cls(cfg, spec)
        self.target = copy.deepcopy(self.net)
        self.target.requires_grad_(False)
        self._q_params = list(self.net.parameters())
        self.q_opt = torch.optim.Adam(self._q_params, lr=a.lr_q, eps=a.adam_eps)
        self.last_target_update = 0

    def on_episodes(self, total_episodes: int) -> None:
        if self.target_copy_due(total_episodes):
            self.target.load_state_dict(self.net.state_dict())

    def extra_loss(
        self, h: Tensor, avail: Tensor, steps: Tensor
    ) -> dict[str, tuple[float, Tensor]]:
        """Family-specific losses added to the TD loss: h [G, N, H] (online, with grad),
        avail Bool[G, N, A], steps Float[G] (1 on steps inside an episode) -> name ->
        (weight, loss); {} by default."""
        return {}

    def update(self, batch: Batch, schedules=None) -> dict[str, float]:
        """One Q step. batch: obs [B,T+1,N,O], avail [B,T+1,N,A], actions [B,T,N], rewards
        [B,T], terminated [B,T], mask [B,T], adjacency [B,T+1,N,M] (the graphs acted on)."""
        a = self.cfg.algo
        obs, actions = batch.obs, batch.actions.long()
        B, T1, N = obs.shape[:3]
        G, T = B * T1, T1 - 1
        adj = batch.adjacency.reshape(G, N, -1)
        avail = batch.avail.reshape(G, N, -1).bool()
        mask, rewards = batch.mask.float(), batch.rewards.float()
        cont = 1.0 - batch.terminated.float()
        prev = prev_actions(actions)
        h = self.net.rnn(obs, prev)
        H = h.shape[-1]
        groups = group(adj, 2)
        f = self.net.factors(h.reshape(G, N, H), adj, groups=groups)
        taken = torch.cat([actions, torch.zeros(B, 1, N, dtype=torch.long)], 1).reshape(G, N)
        q = f.value_at(taken).reshape(B, T1)[:, :T]
        # Double Q: the online solver on the stored graphs, on the steps a target
        # bootstraps from (1 .. length); the target net scores its joint action at t+1.
        u_star = greedy_where_bootstrapped(self.net.greedy, f, avail, mask)
        with torch.no_grad():
            h_t = self.target.rnn(obs, prev).reshape(G, N, H)
            ft = self.net.factors(h_t, adj, heads=self.target.heads, groups=groups)
            q_next = ft.value_at(u_star).reshape(B, T1)[:, 1:]
            y = rewards + a.gamma * cont * q_next
        loss_q = masked_mean((q - y).pow(2), mask)
        steps = torch.cat([mask, torch.zeros(B, 1)], 1).reshape(G)
        extra = self.extra_loss(h.reshape(G, N, H), avail, steps)
        loss = loss_q + sum(w * x for w, x in extra.values())
        self.q_opt.zero_grad(set_to_none=True)
        loss.backward()
        gn = nn.utils.clip_grad_norm_(self._q_params, a.grad_clip_q)
        self.q_opt.step()
        stats = {
            "loss_q": loss_q.item(),
            "grad_norm_q": float(gn),
            "q_taken_mean": masked_mean(q.detach(), mask).item(),
        }
        stats.update({k: x.item() for k, (_, x) in extra.items()})
        return stats

    def state_dict(self) -> dict:
        return {
            "net": self.net.state_dict(),
            "target": self.target.state_dict(),
            "q_opt": self.q_opt.state_dict(),
            "last_target_update": self.last_target_update,
        }

    def load_state_dict(self, state: dict) -> None:
        self.net.load_state_dict(state["net"])
        self.target.load_state_dict(state["target"])
        load_optimizer(self.q_opt, state["q_opt"])
        self.last_target_update = int(state["last_target_update"])


class MaxPlusPairwisePolicy(PairwisePolicy):
    """A pairwise policy that solves its graph by max-plus (anytime)."""

    def __init__(self, cfg, spec):
        super().__init__(cfg, spec)
        self.iterations, self.damping = cfg.algo.maxplus_iterations, cfg.algo.maxplus_damping

    def greedy(self, f: Factors, avail: Tensor) -> Tensor:
        actions, _ = max_plus(f.graph(avail), iterations=self.iterations, damping=self.damping)
        return actions


class DCGPolicy(MaxPlusPairwisePolicy):
    """The fixed full pairwise graph, utilities / |V| and payoffs / |E|, max-plus."""

    scaling = "mean"

    def __init__(self, cfg, spec):
        super().__init__(cfg, spec)
        self.register_buffer("fixed_adj", full_pairwise(spec.n_agents), persistent=False)
        self.n_factors = self.fixed_adj.shape[1]

    def choose_graph(self, h: Tensor, avail: Tensor) -> Tensor:
        return self.fixed_adj.expand(h.shape[0], -1, -1)


@register("dcg", settings=MaxPlusSettings)
class DCG(PairwiseCG):
    policy_cls = DCGPolicy
