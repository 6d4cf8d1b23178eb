"""Where a DDFG checkpoint's HO-PP return goes: per greedy episode, the prey captured
(+10 each), the failed catches (one penalty each: a prey with 1 .. n_catchers-1 agents
catching at it), the episode length and the catch actions per step.

    python -m experiments.probes.catch_stats runs/X/checkpoints/latest.pt [--episodes 20]
        [--seed 777]

A return of 30 can be 6 captures and 30 failed catches (fast, reckless) or 4 captures and
10 (slow, careful): the return alone does not say which.
"""

from __future__ import annotations

import json

import numpy as np

from experiments.probes.common import CATCH, GreedyEpisodes, load_algo, probe_parser, split_reward


def catch_stats(checkpoint: str, episodes: int = 20, seed: int = 777) -> dict:
    # seed: the sampled graph's draws too
    state, cfg, algo = load_algo(checkpoint, seed=seed)
    if cfg.env.name != "hopp" or cfg.env.time_penalty != 0:
        raise SystemExit("catch_stats: needs HO-PP with env.time_penalty=0")
    run = GreedyEpisodes(algo, cfg, episodes, seed, factors=False)
    catch_acts = np.zeros(episodes)
    for step in run:
        catch_acts += (step.actions.numpy() == CATCH).sum(1) * step.live
    caps, fails = (x.sum(1) for x in split_reward(run.rewards, cfg.env.penalty))
    length = run.ran.sum(1)
    return {
        "checkpoint": str(checkpoint),
        "env_steps": state["learner"]["counters"]["env_steps"],
        "episodes": episodes,
        "return": round(float(run.rewards.sum(1).mean()), 2),
        "captures": round(float(caps.mean()), 2),
        "failed_catches": round(float(fails.mean()), 2),
        "all_caught": round(float((caps == cfg.env.n_prey).mean()), 2),
        "length": round(float(length.mean()), 1),
        "catch_actions_per_step": round(float((catch_acts / length).mean()), 3),
    }


def main(argv: list[str] | None = None) -> None:
    ap = probe_parser(__doc__, episodes=20, seed=777)
    args = ap.parse_args(argv)
    print(json.dumps(catch_stats(args.checkpoint, args.episodes, args.seed)))


if __name__ == "__main__":
    main()
