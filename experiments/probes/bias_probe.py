"""What per-episode action-bias exploration does to a trained policy's catching: training
episodes (epsilon 0.05) of a checkpoint's policy with ``algo.explore_bias_std=S``.

    python -m experiments.probes.bias_probe runs/X/checkpoints/latest.pt --std 0 1 3 10
        [--prob 1.0]

Prints per S: the mean share of the steps with catch available at which catch was taken,
the share of episodes that take it at > 50% / > 80% of them, the capture steps and the
return per episode (64 episodes over 32 envs).
"""

from __future__ import annotations

import argparse

import numpy as np

from ddfg.envs.registry import make_batch_env
from ddfg.rollout import ActorWorker
from experiments.probes.common import CATCH, collect, load_algo


def probe(cfg, algo, std: float, prob: float, episodes: int = 64) -> str:
    w = ActorWorker(
        make_batch_env(cfg.env, 32, 5),
        algo.make_policy(),
        seed=3,
        epsilon=0.05,
        explore_bias=std,
        explore_bias_prob=prob,
    )
    eps = collect(w, episodes)
    share, caps = [], 0
    for e in eps:
        T = e.env_steps
        can = e.avail[:T, :, CATCH].astype(bool)
        share.append(float((e.actions[:T][can] == CATCH).mean()) if can.any() else 0.0)
        caps += int((e.rewards > 0).sum())
    s = np.array(share)
    ret = np.mean([e.episode_return for e in eps])
    return (
        f"| {std:g} | {s.mean():.3f} | {(s > 0.5).mean():.2f} | {(s > 0.8).mean():.2f} "
        f"| {caps / len(eps):.3f} | {ret:.1f} |"
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--std", type=float, nargs="+", default=[0.0, 1.0, 3.0, 10.0])
    ap.add_argument("--prob", type=float, default=1.0)
    args = ap.parse_args(argv)
    _, cfg, algo = load_algo(args.checkpoint)
    print(
        "| bias std | catch share where available | episodes > 50% | > 80% "
        "| capture steps / episode | return / episode |"
    )
    print("|---|---|---|---|---|---|")
    for std in args.std:
        print(probe(cfg, algo, std, args.prob))


if __name__ == "__main__":
    main()
