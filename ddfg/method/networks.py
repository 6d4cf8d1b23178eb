"""Networks shared by the value-based algorithms: the agent RNN and the factor heads.

Shapes: B batch, T time, N agents, H hidden, A actions, K CP rank, F factors.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

RNN_ENCODERS = ("fc", "fc2_ln")


class AgentRNN(nn.Module):
    """One GRU shared by all agents: h_t^i = GRU(h_{t-1}^i, enc([o_t^i, u_{t-1}^i, id_i])),
    then LayerNorm.

    ``encoder``: ``fc`` (Linear + ReLU) or ``fc2_ln`` (twice Linear + ReLU + LayerNorm, the
    paper's code). ``orthogonal``: orthogonal init of the Linear and GRU weights (zero
    biases). ``act_on_raw``: ``step`` hands the actors the raw GRU state where training uses
    the LayerNorm'd one (a mismatch in the paper's code, kept as a setting to reproduce it).
    ``forward`` runs whole sequences (learner); ``step`` one step (actors). Both use the same
    ``nn.GRU`` so actors and learner compute identical hidden states.
    """

    def __init__(
        self,
        obs_dim: int,
        n_agents: int,
        n_actions: int,
        hidden_dim: int = 64,
        *,
        agent_id: bool = True,
        last_action: bool = True,
        encoder: str = "fc",
        orthogonal: bool = False,
        act_on_raw: bool = False,
    ):
        super().__init__()
        if encoder not in RNN_ENCODERS:
            raise ValueError(f"encoder {encoder!r}: expected one of {RNN_ENCODERS}")
        self.n_agents, self.n_actions, self.hidden_dim = n_agents, n_actions, hidden_dim
        self.agent_id, self.last_action, self.act_on_raw = agent_id, last_action, act_on_raw
        in_dim = obs_dim + (n_actions if last_action else 0) + (n_agents if agent_id else 0)
        self.fc = nn.Linear(in_dim, hidden_dim)
        self.enc2 = None
        if encoder == "fc2_ln":
            self.enc2 = nn.Sequential(
                nn.LayerNorm(hidden_dim),
                nn.Linear(hidden_dim, hidden_dim),
                nn.ReLU(),
                nn.LayerNorm(hidden_dim),
            )
        self.gru = nn.GRU(hidden_dim, hidden_dim)
        self.norm = nn.LayerNorm(hidden_dim)
        if orthogonal:
            for name, p in self.named_parameters():
                if p.dim() >= 2:
                    nn.init.orthogonal_(p)
                elif "bias" in name:
                    nn.init.zeros_(p)

    @classmethod
    def of(cls, a, spec) -> AgentRNN:
        """From an ``AlgoConfig`` and an ``EnvSpec``."""
        return cls(
            spec.obs_dim,
            spec.n_agents,
            spec.n_actions,
            a.hidden_dim,
            agent_id=a.agent_id,
            last_action=a.last_action,
            encoder=a.rnn_encoder,
            orthogonal=a.orthogonal_init,
            act_on_raw=a.act_on_raw_hidden,
        )

    def encode(self, x: Tensor) -> Tensor:
        x = torch.relu(self.fc(x))
        return x if self.enc2 is None else self.enc2(x)

    def inputs(self, obs: Tensor, prev_actions: Tensor) -> Tensor:
        """obs [..., N, O] (any dtype), prev_actions [..., N] long (-1 = none) -> [..., N, in]."""
        parts = [obs.float()]
        if self.last_action:
            onehot = torch.zeros(*prev_actions.shape, self.n_actions, device=obs.device)
            valid = prev_actions >= 0
            idx = prev_actions.clamp(min=0).unsqueeze(-1)
            onehot.scatter_(-1, idx, valid.unsqueeze(-1).float())
            parts.append(onehot)
        if self.agent_id:
            eye = torch.eye(self.n_agents, device=obs.device)
            parts.append(eye.expand(*obs.shape[:-1], self.n_agents))
        return torch.cat(parts, dim=-1)

    def forward(self, obs: Tensor, prev_actions: Tensor) -> Tensor:
        """obs [B, T, N, O], prev_actions [B, T, N] -> normalised hidden [B, T, N, H]."""
        B, T, N = prev_actions.shape
        x = self.encode(self.inputs(obs, prev_actions))
        x = x.permute(1, 0, 2, 3).reshape(T, B * N, -1)
        y, _ = self.gru(x)
        return self.norm(y.reshape(T, B, N, -1).permute(1, 0, 2, 3))

    def step(self, obs: Tensor, prev_actions: Tensor, h: Tensor) -> tuple[Tensor, Tensor]:
        """obs [B, N, O], prev_actions [B, N], h [B, N, H] raw GRU state -> (normed, new raw)
        (with ``act_on_raw``: (raw, new raw))."""
        B, N = prev_actions.shape
        x = self.encode(self.inputs(obs, prev_actions)).reshape(1, B * N, -1)
        _, h_new = self.gru(x, h.reshape(1, B * N, -1))
        h_new = h_new.reshape(B, N, -1)
        return (h_new if self.act_on_raw else self.norm(h_new)), h_new

    def initial_state(self, batch: int) -> Tensor:
        return torch.zeros(batch, self.n_agents, self.hidden_dim, device=self.norm.weight.device)


def slotwise_linear(lin: nn.Linear, h: Tensor, agents: Tensor) -> Tensor:
    """``lin`` applied to the concatenated hidden states of each factor's agents, computed
    as per-agent projections summed over slots (the layer is linear in each slot's block).

    h [G, N, H], agents Long[G, F, k], lin: Linear(k*H -> O) -> [G, F, O]. Projecting the N
    agents once and gathering O-wide rows is far cheaper than gathering k*H-wide inputs for
    every factor (N << F*k, O << H).
    """
    G, N, H = h.shape
    F, k = agents.shape[1], agents.shape[2]
    out = lin.out_features
    # weight [O, k*H] -> per-slot blocks stacked: [k*O, H]
    w = lin.weight.reshape(out, k, H).transpose(0, 1).reshape(k * out, H)
    proj = (h.reshape(G * N, H) @ w.t()).reshape(G * N * k, out)
    base = (torch.arange(G, device=h.device) * N).view(G, 1, 1)
    idx = ((base + agents) * k + torch.arange(k, device=h.device)).reshape(-1)
    return proj.index_select(0, idx).reshape(G, F, k, out).sum(2) + lin.bias


def signed_root(x: Tensor, k: int) -> Tensor:
    """sign(x) |x|^(1/k): the product of k such factors has the scale of one output."""
    if k == 1:
        return x
    # The epsilon keeps the gradient finite at 0.
    return torch.sign(x) * (x.abs() + 1e-6).pow(1.0 / k)


class FactorHeads(nn.Module):
    """One CP-decomposed head per order k, shared by all factors of that order.

    Order k: ``Linear(k*H -> k*K*A)`` on the hidden states of the factor's agents in
    ascending index order, a signed k-th root, then Q(u_1..u_k) = sum_r prod_d f[d, r, u_d].

    ``symmetric`` (off by default; DCG's payoffs): an order-2 factor over (i, j) is the mean
    of the head applied to (i, j) and to (j, i), f(u_i, u_j) = (f_ij(u_i, u_j) +
    f_ji(u_j, u_i)) / 2, returned as CP vectors of rank 2K (the two halves side by side).
    """

    def __init__(
        self,
        hidden_dim: int,
        n_actions: int,
        max_order: int,
        rank: int = 1,
        out_gain: float = 0.01,
        *,
        symmetric: bool = False,
        root: bool = True,
    ):
        """``root=False``: raw products of the slots (order-k payoffs start near gain^k)."""
        super().__init__()
        self.n_actions, self.rank, self.max_order = n_actions, rank, max_order
        self.symmetric, self.root = symmetric, root
        self.heads = nn.ModuleList()
        for k in range(1, max_order + 1):
            lin = nn.Linear(k * hidden_dim, k * rank * n_actions)
            # Small outputs at the start (the lineage's output gain 0.01).
            nn.init.orthogonal_(lin.weight, gain=out_gain)
            nn.init.zeros_(lin.bias)
            self.heads.append(lin)

    def cp(self, h_cat: Tensor, k: int) -> Tensor:
        """h_cat [..., k*H] -> CP vectors [..., k, K, A] (after the signed root)."""
        return self._shape(self.heads[k - 1](h_cat), k)

    def cp_of(self, h: Tensor, agents: Tensor) -> Tensor:
        """h [G, N, H], agents Long[G, F, k] (ascending) -> CP vectors [G, F, k, K, A]."""
        k = agents.shape[-1]
        cp = self._shape(slotwise_linear(self.heads[k - 1], h, agents), k)
        if not (self.symmetric and k == 2):
            return cp
        # the head on (j, i), its slots swapped back to (i, j); each half weighs 1/2
        rev = self._shape(slotwise_linear(self.heads[1], h, agents.flip(-1)), 2).flip(-3)
        half = torch.tensor([0.5, 1.0], dtype=cp.dtype, device=cp.device).view(2, 1, 1)
        return torch.cat([cp, rev], dim=-2) * half

    def _shape(self, out: Tensor, k: int) -> Tensor:
        out = out.reshape(*out.shape[:-1], k, self.rank, self.n_actions)
        return signed_root(out, k) if self.root else out

    @staticmethod
    def dense(cp: Tensor) -> Tensor:
        """CP vectors [..., k, K, A] -> dense table [..., A, ..., A] (k axes)."""
        k = cp.shape[-3]
        if cp.shape[-2] == 1:  # rank 1: a plain outer product, no rank axis to sum
            table = cp[..., 0, 0, :]
            for d in range(1, k):
                table = table.unsqueeze(-1) * cp[..., d, 0, :].reshape(
                    *cp.shape[:-3], *([1] * d), cp.shape[-1]
                )
            return table
        table = cp[..., 0, :, :]  # [..., K, A]
        for d in range(1, k):
            table = table.unsqueeze(-1) * cp[..., d, :, :].reshape(
                *cp.shape[:-3], cp.shape[-2], *([1] * d), cp.shape[-1]
            )
        return table.sum(dim=-(k + 1))

    @staticmethod
    def at(cp: Tensor, actions: Tensor) -> Tensor:
        """CP vectors [..., k, K, A], actions [..., k] -> values [...] (differentiable)."""
        idx = actions.unsqueeze(-1).unsqueeze(-1).expand(*actions.shape, cp.shape[-2], 1)
        picked = cp.gather(-1, idx).squeeze(-1)  # [..., k, K]
        return picked.prod(dim=-2).sum(dim=-1)


class ValueHeads(nn.Module):
    """V_j: one linear head per order on the concatenated hidden states (graph advantages)."""

    def __init__(self, hidden_dim: int, max_order: int):
        super().__init__()
        self.heads = nn.ModuleList(nn.Linear(k * hidden_dim, 1) for k in range(1, max_order + 1))

    def forward(self, h_cat: Tensor, k: int) -> Tensor:
        return self.heads[k - 1](h_cat).squeeze(-1)

    def of(self, h: Tensor, agents: Tensor) -> Tensor:
        """h [G, N, H], agents Long[G, F, k] -> V_j [G, F]."""
        return slotwise_linear(self.heads[agents.shape[-1] - 1], h, agents).squeeze(-1)
