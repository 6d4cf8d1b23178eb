"""Why a DDFG checkpoint never catches: in greedy HO-PP episodes, at every step where some
prey has >= n_catchers agents able to catch it, compare Q_tot of the greedy joint action
with Q_tot of the same joint action but those agents catching (a joint catch that would
succeed), under the sampled graph and under the full order-Dmax graph over those agents.

    python scripts/diagnose_catch.py runs/X/checkpoints/latest.pt [--episodes 10]

Prints, over such steps: how often the greedy action already catches, how often Q_tot
prefers the joint catch (sampled graph), how often a factor holds all the catchers, and
the mean Q_tot gap (joint catch - greedy) in normalised-reward units.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ddfg.envs.registry import (
    make_batch_env,  # noqa: E402
)
from learner import checkpoint as ckpt  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from catch_stats import keep_going  # noqa: E402

CATCH = 5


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


def greedy_step(net, env, obs, st, avail, prev, hidden):
    """One greedy step of a DDFG net on a batch env (evaluation graph, epsilon 0) ->
    (adjacency, factors, greedy joint actions Long[E, N], next hidden), without grad."""
    with torch.no_grad():
        h, hidden_new = net.rnn.step(torch.as_tensor(obs), prev, hidden)
        adj, _ = net.sample_graph(h, torch.as_tensor(st), torch.as_tensor(env.alive()), greedy=True)
        f = net.factors(h, adj)
        greedy = net.greedy(f, torch.as_tensor(avail, dtype=torch.bool))
    return adj, f, greedy, hidden_new


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("checkpoint")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=12345)
    args = ap.parse_args()
    torch.manual_seed(args.seed)  # --seed picks the sampled graph's draws too
    state, cfg, algo = ckpt.load_algo(args.checkpoint)
    pol = algo.make_policy()
    net = pol.net if hasattr(pol, "net") else algo.net
    env = make_batch_env(cfg.env, args.episodes, args.seed)
    obs, st, avail = env.reset()
    N, k = env.n_agents, cfg.env.n_catchers
    hidden = pol.initial_state(args.episodes)
    prev = torch.full((args.episodes, N), -1)
    n_sit = n_greedy_catch = n_prefer = n_factor = 0
    gaps, parts = [], {}
    live = np.ones(args.episodes, dtype=bool)  # episodes still running (all caught: done)
    for _t in range(cfg.env.max_steps):
        adj, f, greedy, hidden_new = greedy_step(net, env, obs, st, avail, prev, hidden)
        with torch.no_grad():
            q_greedy = f.value_at(greedy)
        apos, ppos, palive = env.agent_positions, env.prey_positions, env.prey_alive
        for b in range(args.episodes):
            if not live[b]:
                continue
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
        act = greedy.numpy()
        obs, st, avail, _, term, trunc = env.step(act)
        nxt = keep_going(env, live, term, trunc, obs, st, avail)
        if nxt is None:
            break
        obs, st, avail = nxt
        hidden, prev = hidden_new, greedy.clone()
    out = {
        "checkpoint": args.checkpoint,
        "situations": n_sit,
        "greedy_catches": n_greedy_catch,
        "q_prefers_joint_catch": int(n_prefer),
        "a_factor_holds_the_catchers": n_factor,
        "mean_gap": float(np.mean(gaps)) if gaps else None,
        "median_gap": float(np.median(gaps)) if gaps else None,
        "mean_gap_by_order": {d: float(np.mean(v)) for d, v in sorted(parts.items())},
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
