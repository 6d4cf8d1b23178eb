"""What a learned graph adds, at one checkpoint: the same trained Q evaluated greedily under
several evaluation-graph rules on the same start states (each env of the same seed in every
arm), and the paired difference of each rule against ``uniform``.

    python scripts/graph_ablation.py runs/X/checkpoints/latest.pt [--episodes 100]
        [--seeds 0,7] [--rules sample,uniform,topk]

``sample`` draws from the learned graph policy (training's rule), ``uniform`` from a uniform
one (what ``algo.graph_policy=random`` draws), ``topk`` takes each factor's Dmax most probable
agents. The Q function was trained on the learned graph's draws, so ``uniform`` also asks it
to act on graphs it saw less of: a learned graph ahead here is necessary, not sufficient,
for it to beat a uniform graph trained as such. Prints one JSON line per rule.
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
from ddfg.rollout import evaluate_policy  # noqa: E402
from launch.local import EVAL_SEED_OFFSET  # noqa: E402
from learner import checkpoint as ckpt  # noqa: E402


def paired(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Mean and standard error of the per-episode difference a - b (same start states)."""
    d = np.asarray(a, float) - np.asarray(b, float)
    se = float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else float("nan")
    return float(d.mean()), se


def ablate(checkpoint: str, episodes: int, seeds: list[int], rules: list[str]) -> list[dict]:
    """One row per rule: mean return over len(seeds) x episodes, factor distance, and the
    paired difference against ``uniform`` (when it is among the rules)."""
    returns: dict[str, list[float]] = {r: [] for r in rules}
    dist: dict[str, list[float]] = {r: [] for r in rules}
    for rule in rules:
        _, cfg, algo = ckpt.load_algo(checkpoint, {"eval": {"graph": rule}})
        for seed in seeds:
            torch.manual_seed(seed)  # the graph draws
            env = make_batch_env(cfg.env, episodes, seed + EVAL_SEED_OFFSET)
            res = evaluate_policy(env, algo.make_policy(), episodes, seed=seed, per_episode=True)
            returns[rule] += res["test_returns"]
            if "test_factor_distance" in res:
                dist[rule].append(res["test_factor_distance"])
    rows = []
    for rule in rules:
        row = {
            "rule": rule,
            "episodes": len(returns[rule]),
            "return_mean": round(float(np.mean(returns[rule])), 2),
        }
        if dist[rule]:
            row["factor_distance"] = round(float(np.mean(dist[rule])), 2)
        if "uniform" in rules and rule != "uniform":
            diff, se = paired(returns[rule], returns["uniform"])
            row["minus_uniform"], row["se"] = round(diff, 2), round(se, 2)
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint")
    p.add_argument("--episodes", type=int, default=100, help="per seed")
    p.add_argument("--seeds", default="0,7", help="env seeds (comma-separated)")
    p.add_argument("--rules", default="sample,uniform,topk", help="eval.graph rules")
    args = p.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    for row in ablate(args.checkpoint, args.episodes, seeds, args.rules.split(",")):
        print(json.dumps(row))


if __name__ == "__main__":
    main()
