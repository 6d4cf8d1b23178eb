"""How far a DDFG checkpoint's Q_tot is from the return its greedy policy gets: greedy HO-PP
episodes (any env the registry makes), Q_tot of each step's greedy joint action against the
discounted return that followed it, both in the learner's normalised-reward units (its
running reward scale). Only steps with at least --horizon steps left before the limit are
scored, so the cut-off tail of the return hardly matters (gamma^100 = 0.13 at 0.98).

    python -m experiments.probes.q_bias runs/X/checkpoints/latest.pt [--episodes 20]
        [--horizon 100]

A Q_tot far above the return is overestimation: the max over joint actions in the TD
target lifting the values, which is what can make a lone catch look worth its penalty.
"""

from __future__ import annotations

import json

import numpy as np
import torch

from experiments.probes.common import GreedyEpisodes, load_algo, probe_parser


def reward_scale(q_buffer: dict) -> float:
    """1 / the running reward std the learner divides by (1 without one)."""
    n, m2 = float(q_buffer.get("r_count", 0)), float(q_buffer.get("r_m2", 0.0))
    std = (m2 / (n - 1)) ** 0.5 if n > 1 else 0.0
    return 1.0 / std if std > 1e-6 else 1.0


def discounted(r: np.ndarray, gamma: float) -> np.ndarray:
    """Return-to-go of rewards [E, T] (zeros past an episode's end) -> [E, T]."""
    g, acc = np.zeros_like(r), np.zeros(r.shape[0])
    for t in range(r.shape[1] - 1, -1, -1):
        acc = r[:, t] + gamma * acc
        g[:, t] = acc
    return g


def q_bias(checkpoint: str, episodes: int = 20, horizon: int = 100, seed: int = 999) -> dict:
    state, cfg, algo = load_algo(checkpoint, seed=seed)  # seed: the sampled graph's draws too
    scale = reward_scale(state["learner"].get("q_buffer", {}))
    T = cfg.env.max_steps
    run = GreedyEpisodes(algo, cfg, episodes, seed)
    qs = np.zeros((episodes, T))
    for step in run:
        with torch.no_grad():
            qs[:, step.t] = step.factors.value_at(step.actions).numpy()
    rs = run.rewards * scale
    g = discounted(rs, cfg.algo.gamma)
    scored = run.ran & (np.arange(T)[None, :] < T - horizon)
    if not scored.any():
        raise SystemExit(f"q_bias: no step has {horizon} steps left (env.max_steps={T})")
    return {
        "checkpoint": str(checkpoint),
        "env_steps": state["learner"]["counters"]["env_steps"],
        "reward_scale": round(scale, 4),
        "greedy_return": round(float(rs.sum(1).mean() / scale), 2),
        "q_tot_mean": round(float(qs[scored].mean()), 3),
        "return_to_go_mean": round(float(g[scored].mean()), 3),
        "overestimation": round(float((qs - g)[scored].mean()), 3),
    }


def main(argv: list[str] | None = None) -> None:
    ap = probe_parser(__doc__, episodes=20, seed=999)
    ap.add_argument("--horizon", type=int, default=100)
    args = ap.parse_args(argv)
    print(json.dumps(q_bias(args.checkpoint, args.episodes, args.horizon, args.seed)))


if __name__ == "__main__":
    main()
