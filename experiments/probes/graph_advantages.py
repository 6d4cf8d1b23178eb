"""What the graph policy's PPO step sees, per order of the sampled factors: a DDFG
checkpoint's per-factor advantages (as ``DDFG.graph_update`` computes them: factor j's Q at
the greedy joint action minus its V, GAE over time, standardised over the batch) on its
latest stored episodes, grouped by how many distinct agents each sampled factor holds.

    python -m experiments.probes.graph_advantages runs/X/checkpoints/latest.pt [--episodes 32]

A mean standardised advantage above 0 for an order means the update raises the
probability of the samples of that order: for low orders, the draws that repeat an agent,
which a more peaked per-factor distribution makes likelier. Reads the checkpoint's Q replay
(``checkpoint.keep_q_buffer=true``), else its graph buffer (the last 8 episodes).
"""

from __future__ import annotations

import json
import sys

import torch

from ddfg.algos.ddfg import factor_advantages
from ddfg.algos.ops import gae
from ddfg.envs.registry import env_spec
from experiments.probes.common import load_state, probe_parser
from learner.learner import Learner


def advantages_by_order(algo, batch) -> dict[int, dict[str, float]]:
    """Per factor order d: its share of the valid factor samples and the means of q_j, v_j,
    the raw GAE and the standardised advantage over them."""
    a = algo.cfg.algo
    T = batch.obs.shape[1] - 1
    mask = batch.mask.float()
    _, q_j, v_j = algo.factor_values(batch)
    with torch.no_grad():
        raw = gae(q_j - v_j, mask, a.gamma * a.gae_lambda)
        adv = factor_advantages(q_j, v_j, mask, a.gamma * a.gae_lambda)
    order = batch.adjacency[:, :T].sum(-2)  # [B, T, M]: distinct agents per factor
    valid = mask.bool().unsqueeze(-1).expand_as(order)
    total = int(valid.sum())
    out = {}
    for d in range(1, algo.net.max_order + 1):
        sel = valid & (order == d)
        n = int(sel.sum())
        if n == 0:
            continue
        out[d] = {
            "share": n / total,
            "q_j": float(q_j[sel].mean()),
            "v_j": float(v_j[sel].mean()),
            "gae": float(raw[sel].mean()),
            "adv": float(adv[sel].mean()),
            "adv_pos_share": float((adv[sel] > 0).float().mean()),
        }
    return out


def main(argv: list[str] | None = None) -> None:
    ap = probe_parser(__doc__, episodes=32)
    args = ap.parse_args(argv)
    state, cfg = load_state(args.checkpoint)
    if cfg.algo.name != "ddfg" or cfg.algo.graph_policy != "learned":
        sys.exit("a DDFG checkpoint with algo.graph_policy=learned")
    learner = Learner(cfg, env_spec(cfg))
    learner.load_state_dict(state["learner"])
    buf = learner.q_replay if len(learner.q_replay) else learner.graph_buffer
    batch = buf.latest(args.episodes)
    res = advantages_by_order(learner.algo, batch)
    print(
        json.dumps(
            {"env_steps": learner.env_steps, "episodes": int(batch.obs.shape[0]), "by_order": res}
        )
    )
    print("order  share   q_j      v_j      gae      adv(std)  adv>0")
    for d, r in res.items():
        print(
            f"{d:>5}  {r['share']:.3f}  {r['q_j']:+.4f}  {r['v_j']:+.4f}  {r['gae']:+.4f}  "
            f"{r['adv']:+.4f}   {r['adv_pos_share']:.3f}"
        )


if __name__ == "__main__":
    main()
