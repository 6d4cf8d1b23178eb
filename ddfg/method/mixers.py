"""Mixing networks of the value-factorisation baselines (learner side only).

Pure modules: per-agent values (and the global state) in, joint values out. Every forward
accepts any leading shape ``...`` (the learner passes ``[B, T]``). Shapes: N agents, A actions,
S state dim, H hidden dim, E embedding widths.

- ``QMixer``: QMIX's monotone hypernetwork mixer.
- ``FeedForwardMixer``: an unrestricted feed-forward mixer (Weighted QMIX's central Q*).
- ``QTranJointQ``, ``QTranJointV``: QTRAN's joint action-value and state-value networks.
- ``QPlexMixer``: QPLEX's duplex dueling (transformation + attention lambda).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def mlp(in_dim: int, hidden: int, out_dim: int, layers: int = 1) -> nn.Sequential:
    """``layers`` hidden ReLU layers of width ``hidden``, then a linear output."""
    mods: list[nn.Module] = []
    d = in_dim
    for _ in range(layers):
        mods += [nn.Linear(d, hidden), nn.ReLU()]
        d = hidden
    mods.append(nn.Linear(d, out_dim))
    return nn.Sequential(*mods)


def one_hot(actions: Tensor, n_actions: int) -> Tensor:
    """Long[..., N] -> float[..., N, A]."""
    return F.one_hot(actions.long(), n_actions).float()


class QMixer(nn.Module):
    """QMIX: Q_tot = w2(s) . ELU(q W1(s) + b1(s)) + b2(s), W1 = |hyper_w1(s)| in R+^{N x E},
    w2 = |hyper_w2(s)| in R+^E, so dQ_tot/dq_i >= 0 for every state.

    ``hyper_w1``/``hyper_w2`` are two-layer hypernetworks (hidden ``hyper``); ``b1`` is linear in
    s, ``b2`` a two-layer net (hidden E), as in the QMIX paper. forward(q [..., N], state
    [..., S]) -> Q_tot [...].
    """

    def __init__(self, n_agents: int, state_dim: int, embed: int = 32, hyper: int = 64):
        super().__init__()
        self.n_agents, self.state_dim, self.embed = n_agents, state_dim, embed
        self.hyper_w1 = mlp(state_dim, hyper, n_agents * embed)
        self.hyper_b1 = nn.Linear(state_dim, embed)
        self.hyper_w2 = mlp(state_dim, hyper, embed)
        self.hyper_b2 = mlp(state_dim, embed, 1)

    def forward(self, q: Tensor, state: Tensor) -> Tensor:
        lead, N, E = q.shape[:-1], self.n_agents, self.embed
        q = q.reshape(-1, 1, N)
        s = state.reshape(-1, self.state_dim).float()
        w1 = self.hyper_w1(s).abs().view(-1, N, E)
        hidden = F.elu(q @ w1 + self.hyper_b1(s).view(-1, 1, E))  # [G, 1, E]
        w2 = self.hyper_w2(s).abs().view(-1, E, 1)
        return (hidden @ w2).view(lead) + self.hyper_b2(s).view(lead)


class FeedForwardMixer(nn.Module):
    """Unrestricted joint value f([s, q_1..q_N]): ``layers`` ReLU layers of width ``embed``.

    Weighted QMIX's central Q*(s, u): q are the chosen-action utilities of Q*'s own agent
    networks. forward(q [..., N], state [..., S]) -> [...].
    """

    def __init__(self, n_agents: int, state_dim: int, embed: int = 256, layers: int = 3):
        super().__init__()
        self.state_dim = state_dim
        self.net = mlp(state_dim + n_agents, embed, 1, layers)

    def forward(self, q: Tensor, state: Tensor) -> Tensor:
        x = torch.cat([state.float(), q], dim=-1)
        return self.net(x).squeeze(-1)


class QTranJointQ(nn.Module):
    """QTRAN's joint action value Q_jt(s, u) = f([s, sum_i g([h_i, onehot(u_i)])]).

    g: per-agent encoder (one ReLU layer of width ``enc``, shared by the agents; the sum keeps
    the input size independent of N, as in the QTRAN paper); f: two ReLU layers of width
    ``embed``. forward(h [..., N, H], actions Long[..., N], state [..., S]) -> [...].
    """

    def __init__(
        self, hidden_dim: int, n_actions: int, state_dim: int, embed: int = 32, enc: int = 64
    ):
        super().__init__()
        self.n_actions = n_actions
        self.encode = mlp(hidden_dim + n_actions, enc, enc)
        self.joint = mlp(state_dim + enc, embed, 1, layers=2)

    def forward(self, h: Tensor, actions: Tensor, state: Tensor) -> Tensor:
        e = self.encode(torch.cat([h, one_hot(actions, self.n_actions)], dim=-1)).sum(-2)
        return self.joint(torch.cat([state.float(), e], dim=-1)).squeeze(-1)


class QTranJointV(nn.Module):
    """QTRAN's state value V_jt(s) = f([s, sum_i g(h_i)]) (widths as ``QTranJointQ``).

    forward(h [..., N, H], state [..., S]) -> [...].
    """

    def __init__(self, hidden_dim: int, state_dim: int, embed: int = 32, enc: int = 64):
        super().__init__()
        self.encode = mlp(hidden_dim, enc, enc)
        self.joint = mlp(state_dim + enc, embed, 1, layers=2)

    def forward(self, h: Tensor, state: Tensor) -> Tensor:
        e = self.encode(h).sum(-2)
        return self.joint(torch.cat([state.float(), e], dim=-1)).squeeze(-1)


class QPlexMixer(nn.Module):
    """QPLEX's duplex dueling mixer.

    Transformation: Q_i(s, u_i) = w_i(s) Q_i(tau_i, u_i) + b_i(s) with w_i > 0, hence
    V_i(s) = w_i V_i + b_i and A_i(s, u_i) = w_i (Q_i - V_i) <= 0.
    Dueling mixing: Q_tot = sum_i V_i(s) + sum_i lambda_i(s, u) A_i(s, u_i), written as
    sum_i Q_i(s, u_i) + sum_i (lambda_i - 1) sg(A_i): the advantages in the lambda term are
    detached (gradients reach A_i only through the plain sum), lambda itself trains.
    lambda_i(s, u) = sum_k lambda_{i,k}(s, u) phi_{i,k}(s) v_k(s) over K heads, with
    lambda_{i,k} = sigmoid(. over [s, onehot(u)]), phi_{i,k} = sigmoid(. over s) and the positive
    key v_k = |. over s| (+ eps): every lambda_i > 0, so the greedy joint action is the
    per-agent argmax (advantage-based IGM).

    w, b: two-layer hypernetworks of width ``embed``; the attention nets are two-layer with
    width ``hyper`` (the K heads share the hidden layer, each has its own output rows).
    forward(q [..., N] at u, v [..., N] = max over available actions, actions Long[..., N],
    state [..., S]) -> Q_tot [...].
    """

    def __init__(
        self,
        n_agents: int,
        n_actions: int,
        state_dim: int,
        embed: int = 32,
        hyper: int = 64,
        heads: int = 4,
    ):
        super().__init__()
        self.n_agents, self.n_actions, self.heads = n_agents, n_actions, heads
        self.hyper_w = mlp(state_dim, embed, n_agents)
        self.hyper_b = mlp(state_dim, embed, n_agents)
        self.key = mlp(state_dim, hyper, heads)  # v_k(s)
        self.agents = mlp(state_dim, hyper, heads * n_agents)  # phi_{i,k}(s)
        self.action = mlp(state_dim + n_agents * n_actions, hyper, heads * n_agents)

    def lambdas(self, actions: Tensor, state: Tensor) -> Tensor:
        """actions Long[..., N], state [..., S] -> lambda [..., N], every entry > 0."""
        s = state.float()
        lead, N, K = actions.shape[:-1], self.n_agents, self.heads
        u = one_hot(actions, self.n_actions).reshape(*lead, N * self.n_actions)
        v = self.key(s).abs() + 1e-10  # [..., K]
        phi = torch.sigmoid(self.agents(s)).view(*lead, K, N)
        lam = torch.sigmoid(self.action(torch.cat([s, u], dim=-1))).view(*lead, K, N)
        return (lam * phi * v.unsqueeze(-1)).sum(-2)

    def transform(self, state: Tensor) -> tuple[Tensor, Tensor]:
        """-> (w [..., N] > 0, b [..., N]) of the transformation."""
        s = state.float()
        return self.hyper_w(s).abs() + 1e-10, self.hyper_b(s)

    def forward(self, q: Tensor, v: Tensor, actions: Tensor, state: Tensor) -> Tensor:
        w, b = self.transform(state)
        q_s = w * q + b
        adv = (w * (q - v)).detach()
        return q_s.sum(-1) + ((self.lambdas(actions, state) - 1.0) * adv).sum(-1)
