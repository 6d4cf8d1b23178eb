"""What a learned graph adds, at one checkpoint: the same trained Q evaluated greedily under
several evaluation-graph rules on the same start states (each env of the same seed in every
arm), and the paired difference of each rule against ``uniform``.

    python -m experiments.probes.graph_ablation runs/X/checkpoints/latest.pt
        [--episodes 100] [--seeds 0,7] [--rules sample,uniform,topk] [--base uniform]

``sample`` draws from the learned graph policy (training's rule), ``uniform`` from a uniform
one (what ``algo.graph_policy=random`` draws), ``topk`` takes each factor's Dmax most probable
agents. ``RULE:F`` draws as RULE with ``eval.factor_fraction=F`` (floor(C(N, Dmax) x F)
uniform factors, e.g. ``uniform:1.0``: 84 for 9 agents, training's 25). The Q function was
trained on the learned graph's draws, so ``uniform`` also asks it to act on graphs it saw
less of: a learned graph ahead here is necessary, not sufficient, for it to beat a uniform
graph trained as such. Prints one JSON line per rule.

Two oracle rules read the env's positions (grid envs: ``agent_positions``), which the graph
policy itself never sees: ``near`` gives each factor a random anchor agent (distinct
anchors while M <= N) and the Dmax - 1 agents nearest it; ``prey`` gives each living prey
(``prey_positions``, ``prey_alive``; in index order, up to M) a factor of its Dmax nearest
agents and fills the other factors as ``near`` does. Distances are Chebyshev, ties broken at
random. They ask how much a graph that knows who stands where could add on this Q: the
headroom a learned graph has, if it could see positions (experiments/log.md §4.17).
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from ddfg.rollout import evaluate_policy
from experiments.probes.common import eval_env, hook_graph, load_algo

ORACLE_RULES = ("near", "prey")


def _nearest(dist: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """dist [..., N] -> the k indices of the smallest entries [..., k], ties at random."""
    noisy = dist + rng.uniform(0.0, 0.5, size=dist.shape)  # integer distances: ties only
    return np.argsort(noisy, axis=-1, kind="stable")[..., :k]


def proximity_graph(
    rule: str,
    agent_pos: np.ndarray,
    n_factors: int,
    order: int,
    rng: np.random.Generator,
    prey_pos: np.ndarray | None = None,
    prey_alive: np.ndarray | None = None,
) -> np.ndarray:
    """An oracle factor graph from positions: agent_pos int [B, N, 2] (prey_pos [B, P, 2],
    prey_alive bool [B, P] for ``prey``) -> adjacency bool [B, N, M], each factor
    min(order, N) distinct agents (rules in the module docstring)."""
    if rule not in ORACLE_RULES:
        raise ValueError(f"unknown oracle rule {rule!r}; known: {', '.join(ORACLE_RULES)}")
    B, N, _ = agent_pos.shape
    k = min(order, N)
    cheb = np.abs(agent_pos[:, :, None, :] - agent_pos[:, None, :, :]).max(-1)  # [B, N, N]
    cheb = cheb + np.where(np.eye(N, dtype=bool), np.inf, 0.0)  # an anchor is not its own
    adj = np.zeros((B, N, n_factors), dtype=bool)
    for b in range(B):
        anchors = np.concatenate([rng.permutation(N) for _ in range(-(-n_factors // N))])
        targets = []
        if rule == "prey":
            live = np.flatnonzero(prey_alive[b])[:n_factors]
            d = np.abs(prey_pos[b, live][:, None, :] - agent_pos[b][None]).max(-1)  # [L, N]
            targets = list(_nearest(d, k, rng))
        for j in range(n_factors):
            if j < len(targets):
                members = targets[j]
            else:
                a = anchors[j]
                members = [a, *_nearest(cheb[b, a], k - 1, rng)]
            adj[b, members, j] = True
    return adj


def _with_oracle(policy, env, rule: str, order: int, rng: np.random.Generator):
    """The policy with its graph replaced by ``proximity_graph`` of the env's state now (the
    worker asks for actions on the env's current observations)."""
    M = policy.n_factors

    def oracle(own, h, state, alive, *, greedy, generator=None):
        adj = proximity_graph(
            rule,
            np.asarray(env.agent_positions),
            M,
            order,
            rng,
            np.asarray(getattr(env, "prey_positions", np.zeros((env.n_envs, 0, 2)))),
            np.asarray(getattr(env, "prey_alive", np.zeros((env.n_envs, 0), bool))),
        )
        return torch.from_numpy(adj), torch.zeros(adj.shape[0], M)

    return hook_graph(policy, env, oracle)


def paired(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Mean and standard error of the per-episode difference a - b (same start states)."""
    d = np.asarray(a, float) - np.asarray(b, float)
    se = float(d.std(ddof=1) / np.sqrt(len(d))) if len(d) > 1 else float("nan")
    return float(d.mean()), se


def ablate(
    checkpoint: str, episodes: int, seeds: list[int], rules: list[str], base: str = "uniform"
) -> list[dict]:
    """One row per rule: mean return over len(seeds) x episodes, factor distance, and the
    paired difference against the rule ``base`` (when it is among the rules)."""
    returns: dict[str, list[float]] = {r: [] for r in rules}
    dist: dict[str, list[float]] = {r: [] for r in rules}
    for rule in rules:
        name, _, fraction = rule.partition(":")
        oracle = name in ORACLE_RULES
        over = {"graph": "sample" if oracle else name}
        if fraction:
            over["factor_fraction"] = float(fraction)
        _, cfg, algo = load_algo(checkpoint, {"eval": over})
        for seed in seeds:
            torch.manual_seed(seed)  # the graph draws
            env = eval_env(cfg, episodes, seed)
            policy = algo.make_policy()
            if oracle:
                if not hasattr(env, "agent_positions"):
                    raise SystemExit(f"rule {rule!r} needs a grid env (agent_positions)")
                rng = np.random.default_rng(seed)
                policy = _with_oracle(policy, env, name, cfg.algo.max_order, rng)
            res = evaluate_policy(env, policy, episodes, seed=seed, per_episode=True)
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
        if base in rules and rule != base:
            diff, se = paired(returns[rule], returns[base])
            row[f"minus_{base}"], row["se"] = round(diff, 2), round(se, 2)
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint")
    p.add_argument("--episodes", type=int, default=100, help="per seed")
    p.add_argument("--seeds", default="0,7", help="env seeds (comma-separated)")
    p.add_argument(
        "--rules",
        default="sample,uniform,topk",
        help="eval.graph rules (RULE:F: with eval.factor_fraction=F), or the oracles near, prey",
    )
    p.add_argument("--base", default="uniform", help="the rule the others are paired against")
    args = p.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    for row in ablate(args.checkpoint, args.episodes, seeds, args.rules.split(","), args.base):
        print(json.dumps(row))


if __name__ == "__main__":
    main()
