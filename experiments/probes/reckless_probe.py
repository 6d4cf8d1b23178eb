"""Where a DDFG checkpoint's failed HO-PP catches come from: in greedy episodes, every
penalised prey-step is split by whether enough agents could have caught that prey
(>= n_catchers able to catch it: a coordination miss) or not (a lone or short catch: no
partner could have made it a capture). For each agent catching in a lone or short catch,
Q_tot of the greedy joint action is compared with the same joint action with that agent
staying instead, split into the identity factors and the sampled factors of each order,
so the part of Q that asks for the reckless catch shows.

    python scripts/reckless_probe.py runs/X/checkpoints/latest.pt [--episodes 20]

The gaps are in normalised-reward units (what Q is trained on); > 0 means Q prefers the
catch over staying.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ddfg.envs.registry import make_batch_env  # noqa: E402
from learner import checkpoint as ckpt  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from catch_stats import keep_going  # noqa: E402
from diagnose_catch import by_order, greedy_step  # noqa: E402

CATCH, STAY = 5, 4


def near(offset: np.ndarray, neighbourhood: int) -> np.ndarray:
    """bool [...]: is each (dr, dc) offset [..., 2] in the 4- or 8-neighbourhood?"""
    a = np.abs(offset)
    if neighbourhood == 8:
        return a.max(-1) == 1
    return a.sum(-1) == 1


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("checkpoint")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=4242)
    args = ap.parse_args()
    torch.manual_seed(args.seed)  # --seed picks the sampled graph's draws too
    state, cfg, algo = ckpt.load_algo(args.checkpoint)
    pol = algo.make_policy()
    net = pol.net if hasattr(pol, "net") else algo.net
    E = args.episodes
    env = make_batch_env(cfg.env, E, args.seed)
    obs, st, avail = env.reset()
    N, k = env.n_agents, cfg.env.n_catchers
    catch_nb = cfg.env.catch_neighbourhood
    capture_nb = getattr(cfg.env, "capture_neighbourhood", 8)
    hidden, prev = pol.initial_state(E), torch.full((E, N), -1)
    live = np.ones(E, dtype=bool)
    counts = {"captures": 0, "coordination_miss": 0, "lone_or_short": 0}
    by_catchers = {}  # failed prey-steps by how many agents caught at them
    gaps, parts = [], {}
    for _t in range(cfg.env.max_steps):
        _, f, greedy, hidden_new = greedy_step(net, env, obs, st, avail, prev, hidden)
        with torch.no_grad():
            q_greedy = f.value_at(greedy)
        act = greedy.numpy()
        apos, ppos, palive = env.agent_positions, env.prey_positions, env.prey_alive
        for b in np.flatnonzero(live):
            for p in np.flatnonzero(palive[b]):
                off = apos[b] - ppos[b, p]  # [N, 2]
                can_count = near(off, capture_nb)
                able = can_count & near(off, catch_nb) & (avail[b, :, CATCH] > 0)
                catching = can_count & (act[b] == CATCH)
                n = int(catching.sum())
                if n >= k:
                    counts["captures"] += 1
                    continue
                if n == 0:
                    continue
                by_catchers[n] = by_catchers.get(n, 0) + 1
                if able.sum() >= k:
                    counts["coordination_miss"] += 1
                    continue
                counts["lone_or_short"] += 1
                for i in np.flatnonzero(catching):
                    alt = greedy[b].clone()
                    alt[i] = STAY
                    both = torch.stack([greedy[b], alt])
                    joint_alt = greedy.clone()
                    joint_alt[b] = alt
                    gaps.append(float(q_greedy[b] - f.value_at(joint_alt)[b]))
                    for d, part in by_order(f, b, both).items():
                        parts.setdefault(d, []).append(float(part[0] - part[1]))
        obs, st, avail, _, term, trunc = env.step(act)
        nxt = keep_going(env, live, term, trunc, obs, st, avail)
        if nxt is None:
            break
        obs, st, avail = nxt
        hidden, prev = hidden_new, greedy.clone()
    out = {
        "checkpoint": args.checkpoint,
        "env_steps": state["learner"]["counters"]["env_steps"],
        "per_episode": {key: round(v / E, 2) for key, v in counts.items()},
        "failed_by_catchers": {n: round(v / E, 2) for n, v in sorted(by_catchers.items())},
        "reckless_gap_mean": round(float(np.mean(gaps)), 4) if gaps else None,
        "reckless_gap_by_order": {d: round(float(np.mean(v)), 4) for d, v in sorted(parts.items())},
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
