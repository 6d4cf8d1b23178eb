"""Where a DDFG checkpoint's HO-PP return goes: per greedy episode, the prey captured
(+10 each), the failed catches (one penalty each: a prey with 1 .. n_catchers-1 agents
catching at it), the episode length and the catch actions per step.

    python scripts/catch_stats.py runs/X/checkpoints/latest.pt [--episodes 20] [--seed 777]

A return of 30 can be 6 captures and 30 failed catches (fast, reckless) or 4 captures and
10 (slow, careful): the return alone does not say which.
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

CATCH = 5
CAPTURE_REWARD = 10.0


def split_reward(r: np.ndarray, penalty: float) -> tuple[np.ndarray, np.ndarray]:
    """Team rewards of one step [E] -> (captures [E], failed catches [E]), for HO-PP with
    no time penalty: r = 10 * captures + penalty * fails, and fails <= n_prey < 10."""
    caps = np.where(r > 0, np.ceil(r / CAPTURE_REWARD - 1e-9), 0.0)
    if penalty == 0:
        return caps, np.zeros_like(caps)
    return caps, np.round((r - CAPTURE_REWARD * caps) / penalty)


def keep_going(env, live, term, trunc, obs, st, avail):
    """After a batch step: ``live`` (bool [E], in place) drops the episodes that ended; a
    finished env is reset (and ignored from then on) to keep the batch going. Returns
    owned copies of (obs, state, avail), or None once every episode has ended."""
    live &= ~(np.asarray(term) | np.asarray(trunc))
    if not live.any():
        return None
    if (~live).any():
        obs, st, avail = env.reset(mask=~live)
    return obs.copy(), st.copy(), avail.copy()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("checkpoint")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=777)
    args = ap.parse_args()
    torch.manual_seed(args.seed)  # --seed picks the sampled graph's draws too
    state, cfg, algo = ckpt.load_algo(args.checkpoint)
    if cfg.env.name != "hopp" or cfg.env.time_penalty != 0:
        raise SystemExit("catch_stats: needs HO-PP with env.time_penalty=0")
    pol = algo.make_policy()
    E = args.episodes
    env = make_batch_env(cfg.env, E, args.seed)
    obs, st, avail = env.reset()
    hidden, prev = pol.initial_state(E), torch.full((E, env.n_agents), -1)
    live = np.ones(E, dtype=bool)
    caps, fails, length, catch_acts, ret = (np.zeros(E) for _ in range(5))
    for _ in range(cfg.env.max_steps):
        out = pol.act(obs, st, avail, env.alive(), prev, hidden, greedy_graph=True)
        act = out.actions.numpy()
        obs, st, avail, r, term, trunc = env.step(act)
        r = np.asarray(r, dtype=np.float64).reshape(E, -1)[:, 0]
        c, f = split_reward(r, cfg.env.penalty)
        caps += c * live
        fails += f * live
        ret += r * live
        length += live
        catch_acts += (act == CATCH).sum(1) * live
        nxt = keep_going(env, live, term, trunc, obs, st, avail)
        if nxt is None:
            break
        obs, st, avail = nxt
        hidden, prev = out.hidden, out.actions
    print(
        json.dumps(
            {
                "checkpoint": args.checkpoint,
                "env_steps": state["learner"]["counters"]["env_steps"],
                "episodes": E,
                "return": round(float(ret.mean()), 2),
                "captures": round(float(caps.mean()), 2),
                "failed_catches": round(float(fails.mean()), 2),
                "all_caught": round(float((caps == cfg.env.n_prey).mean()), 2),
                "length": round(float(length.mean()), 1),
                "catch_actions_per_step": round(float((catch_acts / length).mean()), 3),
            }
        )
    )


if __name__ == "__main__":
    main()
