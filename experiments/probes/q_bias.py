"""How far a DDFG checkpoint's Q_tot is from the return its greedy policy gets: greedy HO-PP
episodes (any env the registry makes), Q_tot of each step's greedy joint action against the
discounted return that followed it, both in the learner's normalised-reward units (its
running reward scale). Only steps with at least --horizon steps left before the limit are
scored, so the cut-off tail of the return hardly matters (gamma^100 = 0.13 at 0.98).

    python scripts/q_bias.py runs/X/checkpoints/latest.pt [--episodes 20] [--horizon 100]

A Q_tot far above the return is overestimation: the max over joint actions in the TD
target lifting the values, which is what can make a lone catch look worth its penalty.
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
from diagnose_catch import greedy_step  # noqa: E402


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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("checkpoint")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--horizon", type=int, default=100)
    ap.add_argument("--seed", type=int, default=999)
    args = ap.parse_args()
    torch.manual_seed(args.seed)  # --seed picks the sampled graph's draws too
    state, cfg, algo = ckpt.load_algo(args.checkpoint)
    pol = algo.make_policy()
    net = pol.net if hasattr(pol, "net") else algo.net
    scale = reward_scale(state["learner"].get("q_buffer", {}))
    E, T = args.episodes, cfg.env.max_steps
    env = make_batch_env(cfg.env, E, args.seed)
    obs, st, avail = env.reset()
    hidden, prev = pol.initial_state(E), torch.full((E, env.n_agents), -1)
    live = np.ones(E, dtype=bool)
    qs, rs, valid = np.zeros((E, T)), np.zeros((E, T)), np.zeros((E, T), dtype=bool)
    for t in range(T):
        _, f, greedy, hidden = greedy_step(net, env, obs, st, avail, prev, hidden)
        with torch.no_grad():
            qs[:, t] = f.value_at(greedy).numpy()
        valid[:, t] = live
        obs, st, avail, r, term, trunc = env.step(greedy.numpy())
        rs[:, t] = np.asarray(r, dtype=np.float64).reshape(E, -1)[:, 0] * live * scale
        nxt = keep_going(env, live, term, trunc, obs, st, avail)
        if nxt is None:
            break
        obs, st, avail = nxt
        prev = greedy
    g = discounted(rs, cfg.algo.gamma)
    scored = valid & (np.arange(T)[None, :] < T - args.horizon)
    if not scored.any():
        raise SystemExit(f"q_bias: no step has {args.horizon} steps left (env.max_steps={T})")
    print(
        json.dumps(
            {
                "checkpoint": args.checkpoint,
                "env_steps": state["learner"]["counters"]["env_steps"],
                "reward_scale": round(scale, 4),
                "greedy_return": round(float(rs.sum(1).mean() / scale), 2),
                "q_tot_mean": round(float(qs[scored].mean()), 3),
                "return_to_go_mean": round(float(g[scored].mean()), 3),
                "overestimation": round(float((qs - g)[scored].mean()), 3),
            }
        )
    )


if __name__ == "__main__":
    main()
