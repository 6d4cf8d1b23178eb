"""Do a trained teams-game network's factor tables hold the teams' joint payoff? For each
run: the interaction strength (``interaction``, Q_tot units) and the graph update's
value score q_j - v_j of team triples against other triples, on 256 exploratory one-step
episodes whose graphs are replaced by 25 uniform distinct triples (so that teams appear
whatever the run's own graph policy does). experiments/log.md §4.5.

    python -m experiments.tools.teams_tables runs/t3-learned-s0 runs/t3-random-s0
        [--episodes 256]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import torch

from ddfg.envs.registry import env_spec, make_batch_env
from ddfg.method.networks import FactorHeads
from ddfg.rollout import ActorWorker
from experiments.probes.common import collect, load_state
from experiments.probes.teams_structure import teams_of
from learner.learner import Learner


def interaction_residual(table: torch.Tensor, d: int) -> torch.Tensor:
    """Tables ``[..., A_1, ..., A_d]`` minus their least-squares additive fit (the mean and
    one main effect per axis): zero exactly when a table is a sum of one-agent terms."""
    axes = list(range(table.dim() - d, table.dim()))
    mu = table.mean(dim=axes, keepdim=True)
    resid = table - mu
    for ax in axes:
        others = [a for a in axes if a != ax]
        resid = resid - (table.mean(dim=others, keepdim=True) - mu)
    return resid


def interaction(f) -> torch.Tensor:
    """Each sampled factor's interaction strength of ``f`` (``ddfg.method.factors.Factors``)
    -> ``[G, M]`` (0 if absent or of order 1): the root mean square of its scaled table once
    its main effects are removed. (The library had this as ``Factors.interaction`` for
    ``algo.graph_advantage=interaction`` until 8ef0dda.)"""
    G = f.unary_cp.shape[0]
    out = torch.zeros(G, f.n_factors + 1, dtype=f.unary_cp.dtype)
    for d, g in f.groups.items():
        if d < 2:
            continue
        table = FactorHeads.dense(f.cps[d].detach())  # [G, F, A, ..., A]
        rms = interaction_residual(table, d).pow(2).flatten(2).mean(-1).sqrt()
        rms = rms * f.scale[d].unsqueeze(-1)
        idx = torch.where(g.valid, g.index, torch.full_like(g.index, f.n_factors))
        out.scatter_add_(1, idx, rms * g.valid)
    return out[:, : f.n_factors]


def uniform_triples(shape, rng) -> np.ndarray:
    """Bool[B, T+1, N, M]: each factor 3 distinct agents drawn uniformly, the same at every step."""
    B, T1, N, M = shape
    adj = np.zeros((B, N, M), dtype=bool)
    for b in range(B):
        for j in range(M):
            adj[b, rng.choice(N, 3, replace=False), j] = True
    return np.repeat(adj[:, None], T1, axis=1)


@torch.no_grad()
def tables(run_dir: Path, n_episodes: int, seed: int = 1) -> dict:
    state, cfg = load_state(run_dir)
    teams = teams_of(cfg, run_dir)
    learner = Learner(cfg, env_spec(cfg))
    algo = learner.algo
    algo.load_state_dict(state["learner"]["algo"])
    worker = ActorWorker(
        make_batch_env(cfg.env, n_episodes, seed),
        algo.make_policy(),
        seed=seed,
        epsilon=lambda _: 1.0,
    )
    for ep in collect(worker, n_episodes):
        learner.insert(ep)
    batch = learner.q_replay.sample(n_episodes)
    adj = uniform_triples(tuple(batch.adjacency.shape), np.random.default_rng(seed))
    batch = dataclasses.replace(batch, adjacency=torch.as_tensor(adj))
    B, T1 = batch.obs.shape[:2]
    _, _, f = algo._factors(algo.net.rnn, algo.net.heads, batch)
    inter = interaction(f).reshape(B, T1, -1)[:, 0].numpy()
    _, q_j, v_j = algo.factor_values(batch)
    score = (q_j - v_j)[:, 0].numpy()
    a0 = adj[:, 0]
    is_team = np.array(
        [
            [frozenset(np.flatnonzero(a0[b, :, j]).tolist()) in teams for j in range(a0.shape[-1])]
            for b in range(B)
        ]
    )
    return {
        "run": str(run_dir),
        "team_factors": int(is_team.sum()),
        "interaction_team": float(inter[is_team].mean()),
        "interaction_other": float(inter[~is_team].mean()),
        "score_team": float(score[is_team].mean()),
        "score_other": float(score[~is_team].mean()),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--episodes", type=int, default=256)
    args = ap.parse_args(argv)
    for r in args.runs:
        print(json.dumps(tables(r, args.episodes)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
