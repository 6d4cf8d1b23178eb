"""Where a DDFG checkpoint's failed HO-PP catches come from: in greedy episodes, every
penalised prey-step is split by whether enough agents could have caught that prey
(>= n_catchers able to catch it: a coordination miss) or not (a lone or short catch: no
partner could have made it a capture). For each agent catching in a lone or short catch,
Q_tot of the greedy joint action is compared with the same joint action with that agent
staying instead, split into the identity factors and the sampled factors of each order,
so the part of Q that asks for the reckless catch shows.

    python -m experiments.probes.reckless_probe runs/X/checkpoints/latest.pt [--episodes 20]

The gaps are in normalised-reward units (what Q is trained on); > 0 means Q prefers the
catch over staying.
"""

from __future__ import annotations

import json

import numpy as np
import torch

from experiments.probes.common import CATCH, STAY, GreedyEpisodes, load_algo, probe_parser
from experiments.probes.diagnose_catch import by_order


def near(offset: np.ndarray, neighbourhood: int) -> np.ndarray:
    """bool [...]: is each (dr, dc) offset [..., 2] in the 4- or 8-neighbourhood?"""
    a = np.abs(offset)
    if neighbourhood == 8:
        return a.max(-1) == 1
    return a.sum(-1) == 1


def reckless(checkpoint: str, episodes: int = 20, seed: int = 4242) -> dict:
    state, cfg, algo = load_algo(checkpoint, seed=seed)  # seed: the sampled graph's draws too
    run = GreedyEpisodes(algo, cfg, episodes, seed)
    env, E = run.env, episodes
    k = cfg.env.n_catchers
    catch_nb = cfg.env.catch_neighbourhood
    capture_nb = getattr(cfg.env, "capture_neighbourhood", 8)
    counts = {"captures": 0, "coordination_miss": 0, "lone_or_short": 0}
    by_catchers = {}  # failed prey-steps by how many agents caught at them
    gaps, parts = [], {}
    for step in run:
        f, greedy, avail = step.factors, step.actions, step.avail
        with torch.no_grad():
            q_greedy = f.value_at(greedy)
        act = greedy.numpy()
        apos, ppos, palive = env.agent_positions, env.prey_positions, env.prey_alive
        for b in np.flatnonzero(step.live):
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
    return {
        "checkpoint": str(checkpoint),
        "env_steps": state["learner"]["counters"]["env_steps"],
        "per_episode": {key: round(v / E, 2) for key, v in counts.items()},
        "failed_by_catchers": {n: round(v / E, 2) for n, v in sorted(by_catchers.items())},
        "reckless_gap_mean": round(float(np.mean(gaps)), 4) if gaps else None,
        "reckless_gap_by_order": {d: round(float(np.mean(v)), 4) for d, v in sorted(parts.items())},
    }


def main(argv: list[str] | None = None) -> None:
    ap = probe_parser(__doc__, episodes=20, seed=4242)
    args = ap.parse_args(argv)
    print(json.dumps(reckless(args.checkpoint, args.episodes, args.seed)))


if __name__ == "__main__":
    main()
