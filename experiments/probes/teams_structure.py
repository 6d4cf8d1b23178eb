"""Does a trained graph policy group the matrix game's hidden teams? For each checkpoint:
the share of sampled factors whose agents are exactly one team, the share of teams held by
at least one factor of a graph, and the greedy return, over B one-step episodes with the
graph drawn as in training (and with the evaluation rule, ``--greedy-graph``). A uniform
graph of distinct triples over 9 agents holds a given triple with probability 1/84 per
factor (experiments/log.md §4.5).

    python -m experiments.probes.teams_structure runs/teams-learned-s0 runs/teams-random-s0
        [--envs 512]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ddfg.envs.registry import make_batch_env
from ddfg.rollout import ActorWorker
from experiments.probes.common import load_algo


def teams_of(cfg, run_dir) -> list[frozenset]:
    """A teams-game run's teams (``env.kwargs.teams``) as frozensets."""
    teams = [frozenset(t) for t in (cfg.env.kwargs or {}).get("teams") or []]
    if not teams:
        raise SystemExit(f"{run_dir}: its env has no teams (env.kwargs.teams)")
    return teams


def structure(run_dir: Path, n_envs: int, greedy_graph: bool, seed: int = 12345) -> dict:
    _, cfg, algo = load_algo(run_dir)
    teams = teams_of(cfg, run_dir)
    env = make_batch_env(cfg.env, n_envs, seed)
    worker = ActorWorker(env, algo.make_policy(), seed=seed, greedy_graph=greedy_graph)
    adj = worker.buf["adjacency"]  # [B, T+1, N, M], filled by step()
    records = worker.step()
    a = np.asarray(adj[:, 0])  # [B, N, M]
    B, _, M = a.shape
    sets = [[frozenset(np.flatnonzero(a[b, :, j]).tolist()) for j in range(M)] for b in range(B)]
    exact = np.mean([[s in teams for s in row] for row in sets]) if M else 0.0
    held = np.mean([[t in set(row) for t in teams] for row in sets]) if M else 0.0
    returns = [r.episode_return for r in records]
    return {
        "run": str(run_dir),
        "graph_policy": cfg.algo.graph_policy,
        "graph": "most probable" if greedy_graph else "sampled",
        "factors": M,
        "factor_is_a_team": round(float(exact), 4),
        "team_held": round(float(held), 4),
        "return_mean": round(float(np.mean(returns)), 3) if returns else None,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--envs", type=int, default=512)
    ap.add_argument("--greedy-graph", action="store_true")
    args = ap.parse_args(argv)
    for r in args.runs:
        print(json.dumps(structure(r, args.envs, args.greedy_graph)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
