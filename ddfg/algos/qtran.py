"""QTRAN-base (Son et al. 2019): per-agent utilities Q_i, a joint action value Q_jt(s, u) and
a state value V_jt(s), tied by the IGM-factorisation conditions

    sum_i Q_i(tau_i, u_i) - Q_jt(s, u) + V_jt(s) = 0 at u = u_bar (the per-agent argmax),
                                                 >= 0 elsewhere.

Loss = L_td + opt_weight L_opt + nopt_weight L_nopt with
    L_td   = (Q_jt(s, u) - y)^2,  y = r + gamma Q_jt^-(s', u_bar') (u_bar' online, scored by
             the target joint net: double Q),
    L_opt  = (sum_i Q_i(u_bar_i) - sg(Q_jt(s, u_bar)) + V_jt(s))^2,
    L_nopt = min(sum_i Q_i(u_i) - sg(Q_jt(s, u)) + V_jt(s), 0)^2   (the base "min" form).
Q_jt reads the agents' hidden states (the shared lower layers of the QTRAN paper) and the
state; only L_td trains it, L_opt/L_nopt train the utilities and V_jt.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ddfg.algos import register
from ddfg.algos.mixing import MixerSettings, MixingAlgorithm, Step
from ddfg.algos.ops import masked_mean, pick
from ddfg.method.mixers import QTranJointQ, QTranJointV


class QTranNets(nn.Module):
    """Q_jt and V_jt; widths: ``algo.mixing_embed`` (joint layers), ``algo.hypernet_embed``
    (the per-agent encoders)."""

    def __init__(self, cfg, spec):
        super().__init__()
        a = cfg.algo
        H, A, S = a.hidden_dim, spec.n_actions, spec.state_dim
        self.q = QTranJointQ(H, A, S, a.mixing_embed, a.hypernet_embed)
        self.v = QTranJointV(H, S, a.mixing_embed, a.hypernet_embed)


@dataclass
class QTranSettings(MixerSettings):
    qtran_opt_weight: float = 1.0
    qtran_nopt_weight: float = 0.1


@register("qtran", settings=QTranSettings)
class QTRAN(MixingAlgorithm):
    def make_mixer(self) -> nn.Module:
        return QTranNets(self.cfg, self.spec)

    def mix(self, s: Step):
        """Q_jt at the executed actions [B, T]."""
        return self.mixer.q(s.h[:, : s.T], s.actions, s.state[:, : s.T])

    def loss(self, s: Step):
        a, T = self.cfg.algo, s.T
        h, state, u_bar = s.h[:, :T], s.state[:, :T], s.greedy[:, :T]
        q_jt = self.mix(s)
        v_jt = self.mixer.v(h, state)
        with torch.no_grad():
            y = s.td_target(self.target_mixer.q(s.h_target, s.greedy, s.state))
            q_jt_bar = self.mixer.q(h.detach(), u_bar, state)
        l_td = masked_mean((q_jt - y).pow(2), s.mask)
        q_sum_bar = pick(s.q[:, :T], u_bar).sum(-1)
        l_opt = masked_mean((q_sum_bar - q_jt_bar + v_jt).pow(2), s.mask)
        gap = s.q_taken.sum(-1) - q_jt.detach() + v_jt
        l_nopt = masked_mean(gap.clamp(max=0.0).pow(2), s.mask)
        loss = l_td + a.qtran_opt_weight * l_opt + a.qtran_nopt_weight * l_nopt
        stats = {
            "loss_td": l_td.item(),
            "loss_opt": l_opt.item(),
            "loss_nopt": l_nopt.item(),
            "q_taken_mean": masked_mean(q_jt.detach(), s.mask).item(),
        }
        return loss, stats
