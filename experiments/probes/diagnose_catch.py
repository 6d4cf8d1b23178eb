"""Why a DDFG checkpoint never catches: in greedy HO-PP episodes, at every step where some
prey has >= n_catchers agents able to catch it, compare Q_tot of the greedy joint action
with Q_tot of the same joint action but those agents catching (a joint catch that would
succeed), under the sampled graph and under the full order-Dmax graph over those agents.

    python -m experiments.probes.diagnose_catch runs/X/checkpoints/latest.pt [--episodes 10]

Prints, over such steps: how often the greedy action already catches, how often Q_tot
prefers the joint catch (sampled graph), how often a factor holds all the catchers, and
the mean Q_tot gap (joint catch - greedy) in normalised-reward units.
"""

from __future__ import annotations

import json

import numpy as np
import torch

from experiments.probes.common import CATCH, GreedyEpisodes, load_algo, probe_parser


def by_order(f, b: int, actions: torch.Tensor) -> dict[str, torch.Tensor]:
    """Q_tot's parts at joint actions [J, N] of graph b: identity factors (order 1) and the
    sampled factors of each order, scaled as in Q_tot -> {"unary"|"d=K": [J]}."""
    from ddfg.method.networks import FactorHeads

    out = {
        "unary": FactorHeads.at(
            f.unary_cp[b : b + 1].expand(len(actions), -1, -1, -1, -1), actions.unsqueeze(-1)
        ).sum(-1)
        * f.scale[1][b]
    }
    for d, g in f.groups.items():
        agents, valid = g.agents[b], g.valid[b]
        u = actions[:, agents.reshape(-1)].reshape(len(actions), *agents.shape)
        vals = FactorHeads.at(f.cps[d][b : b + 1].expand(len(actions), -1, -1, -1, -1), u)
        out[f"d={d}"] = (vals * valid).sum(-1) * f.scale[d][b]
    return out


def diagnose(checkpoint: str, episodes: int = 10, seed: int = 12345) -> dict:
    _, cfg, algo = load_algo(checkpoint, seed=seed)  # seed: the sampled graph's draws too
    run = GreedyEpisodes(algo, cfg, episodes, seed)
    env = run.env
    N, k = env.n_agents, cfg.env.n_catchers
    n_sit = n_greedy_catch = n_prefer = n_factor = 0
    gaps, parts = [], {}
    for step in run:
        f, greedy, adj, avail = step.factors, step.actions, step.adjacency, step.avail
        with torch.no_grad():
            q_greedy = f.value_at(greedy)
        apos, ppos, palive = env.agent_positions, env.prey_positions, env.prey_alive
        for b in np.flatnonzero(step.live):
            for p in range(ppos.shape[1]):
                if not palive[b, p]:
                    continue
                d = np.abs(apos[b] - ppos[b, p]).max(axis=1)
                able = [i for i in range(N) if d[i] == 1 and avail[b, i, CATCH]]
                if len(able) < k:
                    continue
                n_sit += 1
                group = able[:k]
                if sum(int(greedy[b, i]) == CATCH for i in able) >= k:
                    n_greedy_catch += 1
                joint = greedy[b].clone()
                joint[group] = CATCH
                both = torch.stack([greedy[b], joint])
                q_joint = f.value_at(joint[None].expand(len(greedy), -1).contiguous())[b]
                gap = float(q_joint - q_greedy[b])
                for d, part in by_order(f, b, both).items():
                    parts.setdefault(d, []).append(float(part[1] - part[0]))
                gaps.append(gap)
                n_prefer += gap > 0
                cols = adj[b][group].all(0)
                n_factor += bool(cols.any())
    return {
        "checkpoint": str(checkpoint),
        "situations": n_sit,
        "greedy_catches": n_greedy_catch,
        "q_prefers_joint_catch": int(n_prefer),
        "a_factor_holds_the_catchers": n_factor,
        "mean_gap": float(np.mean(gaps)) if gaps else None,
        "median_gap": float(np.median(gaps)) if gaps else None,
        "mean_gap_by_order": {d: float(np.mean(v)) for d, v in sorted(parts.items())},
    }


def main(argv: list[str] | None = None) -> None:
    ap = probe_parser(__doc__, episodes=10, seed=12345)
    args = ap.parse_args(argv)
    print(json.dumps(diagnose(args.checkpoint, args.episodes, args.seed)))


if __name__ == "__main__":
    main()
