"""How often HO-PP captures happen without any learning, by how persistently agents catch:
each agent takes catch with probability P whenever it is available, otherwise a uniformly
random available move (or stay). P = 1/6-ish is what epsilon-greedy exploration does.

    python -m experiments.probes.catch_persistence [key=value ...] [--episodes 200]
        [--p 0.17 0.5 1.0]

The key=value arguments are env settings (e.g. env.catch_neighbourhood=4
env.mask_occupied=false, the released code's rules). Prints a markdown table: per P,
captures, failed catches (penalised prey-steps) and the return per episode at p = -1.
"""

from __future__ import annotations

import argparse

import numpy as np

from ddfg import config as C
from ddfg.envs.registry import make_batch_env
from experiments.probes.common import CATCH, split_reward


def play(env_cfg, p_catch: float, episodes: int, seed: int = 0) -> dict[str, float]:
    """Per-episode means of captures, failed catches (penalised prey-steps) and the return
    (``episodes`` rounded up to whole batches of 50 envs)."""
    B = 50
    rng = np.random.default_rng(seed)
    caps = fails = ret = 0.0
    n = 0
    for r in range(-(-episodes // B)):
        env = make_batch_env(env_cfg, B, seed + r)
        _, _, avail = env.reset()
        live = np.ones(B, dtype=bool)
        while live.any():
            a = np.asarray(avail, dtype=bool)
            moves = a.copy()
            moves[..., CATCH] = False
            pick = (rng.random(moves.shape) * moves).argmax(-1)  # a uniform available move
            catch = a[..., CATCH] & (rng.random(a.shape[:2]) < p_catch)
            actions = np.where(catch, CATCH, pick)
            _, _, avail, reward, term, trunc = env.step(actions)
            reward = np.where(live, reward, 0.0)
            c, f = split_reward(reward, env_cfg.penalty)
            caps, fails = caps + float(c.sum()), fails + float(f.sum())
            ret += float(reward.sum())
            done = term | trunc
            live &= ~done
            if done.any() and live.any():  # finished envs are reset and stepped, not counted
                _, _, fresh = env.reset(done)
                avail = np.where(done[:, None, None], fresh, avail)
        n += B
    return {"captures": caps / n, "failed": fails / n, "return": ret / n}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--p", type=float, nargs="+", default=[1 / 6, 0.5, 1.0])
    ap.add_argument("settings", nargs="*")
    args = ap.parse_args(argv)
    cfg = C.load_config(None, ["env.penalty=-1", "env.time_penalty=0", *args.settings])
    print(f"env: {' '.join(args.settings) or 'defaults'}, {args.episodes} episodes per row")
    print(
        "| P(catch when available) | captures / episode | failed catches / episode "
        "| return / episode |"
    )
    print("|---|---|---|---|")
    for p in args.p:
        s = play(cfg.env, p, args.episodes)
        print(f"| {p:.2f} | {s['captures']:.2f} | {s['failed']:.1f} | {s['return']:.1f} |")


if __name__ == "__main__":
    main()
