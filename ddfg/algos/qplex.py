"""QPLEX (Wang et al. 2021): duplex dueling over the per-agent utilities.

Q_i = V_i + A_i with V_i = max over available actions of Q_i; a state-conditioned positive
transformation (w_i(s) > 0, b_i(s)) and an attention lambda_i(s, u) > 0 (``algo.qplex_heads``
heads over the state and the joint action) give

    Q_tot(s, u) = sum_i V_i(s) + sum_i lambda_i(s, u) A_i(s, u_i),

written as sum_i Q_i(s, u_i) + sum_i (lambda_i - 1) sg(A_i(s, u_i)) (``QPlexMixer``). Every
A_i <= 0 with equality at the per-agent argmax, so that argmax is the greedy joint action
(advantage-based IGM) and the actors' per-agent argmax is exact. TD on Q_tot, double Q.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ddfg.algos import register
from ddfg.algos.mixing import MixerSettings, MixingAlgorithm, Step
from ddfg.algos.ops import masked_max, pick
from ddfg.method.mixers import QPlexMixer


@dataclass
class QPlexSettings(MixerSettings):
    qplex_heads: int = 4
    """Attention heads of the lambda network."""

    def validate(self) -> None:
        super().validate()
        self.need(self.qplex_heads >= 1, "qplex_heads", "must be >= 1")


@register("qplex", settings=QPlexSettings)
class QPLEX(MixingAlgorithm):
    def make_mixer(self) -> nn.Module:
        a = self.cfg.algo
        return QPlexMixer(
            self.spec.n_agents,
            self.spec.n_actions,
            self.spec.state_dim,
            a.mixing_embed,
            a.hypernet_embed,
            a.qplex_heads,
        )

    @staticmethod
    def q_tot(
        mixer: QPlexMixer, q: Tensor, actions: Tensor, avail: Tensor, state: Tensor
    ) -> Tensor:
        """q [..., N, A] utilities, actions Long[..., N], avail Bool[..., N, A], state
        [..., S] -> Q_tot [...]."""
        return mixer(pick(q, actions), masked_max(q, avail), actions, state)

    def mix(self, s: Step) -> Tensor:
        T = s.T
        return self.q_tot(self.mixer, s.q[:, :T], s.actions, s.avail[:, :T], s.state[:, :T])

    def loss(self, s: Step):
        with torch.no_grad():
            q_next = self.q_tot(self.target_mixer, s.q_target, s.greedy, s.avail, s.state)
        return self.td_loss(s, self.mix(s), q_next)
