"""Which agents a trained graph policy prefers, on HO-PP: over greedy episodes of one
checkpoint, each agent's preference N x mean_j p_ij (1 = uniform; the mean of its factors'
first-draw probabilities) grouped by where it stands: next to a live prey (within one cell,
where catch is available) or not, and with another agent within one cell or not
(docs/fidelity.md §4.17).

    python scripts/graph_preferences.py runs/X/checkpoints/latest.pt [--episodes 20]

Prints one JSON line: the mean preference in each group and the share of agent-steps in it.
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


def neighbours(agent_pos: np.ndarray, prey_pos: np.ndarray, prey_alive: np.ndarray):
    """agent_pos [B, N, 2], prey_pos [B, P, 2], prey_alive [B, P] -> (next to a live prey,
    next to another agent): bool [B, N] each (Chebyshev distance 1)."""
    to_prey = np.abs(agent_pos[:, :, None] - prey_pos[:, None]).max(-1)  # [B, N, P]
    by_prey = ((to_prey == 1) & prey_alive[:, None]).any(-1)
    to_agent = np.abs(agent_pos[:, :, None] - agent_pos[:, None]).max(-1)  # [B, N, N]
    return by_prey, (to_agent == 1).any(-1)


def preferences(checkpoint: str, episodes: int, seed: int = 0) -> dict:
    _, cfg, algo = ckpt.load_algo(checkpoint, {"eval": {"graph": "sample"}})
    env = make_batch_env(cfg.env, episodes, seed + EVAL_SEED_OFFSET)
    if not hasattr(env, "agent_positions"):
        raise SystemExit("needs a grid env (agent_positions, prey_positions)")
    policy = algo.make_policy()
    if policy.graph is None:
        raise SystemExit("the checkpoint has no graph policy")
    own, rows = policy.sample_graph, []

    def sample_graph(h, state, alive, *, greedy, generator=None):
        if h.shape[0] == env.n_envs:
            pref = policy.graph_probs(h, state, alive).mean(-1) * h.shape[1]  # [B, N]
            by_prey, by_agent = neighbours(env.agent_positions, env.prey_positions, env.prey_alive)
            rows.append((pref.numpy(), by_prey, by_agent))
        return own(h, state, alive, greedy=greedy, generator=generator)

    policy.sample_graph = sample_graph
    torch.manual_seed(seed)
    evaluate_policy(env, policy, episodes, seed=seed)
    pref, by_prey, by_agent = (np.concatenate([r[i] for r in rows]).ravel() for i in range(3))
    out = {"checkpoint": checkpoint, "agent_steps": int(pref.size)}
    for name, mask in (
        ("next_to_prey", by_prey),
        ("not_next_to_prey", ~by_prey),
        ("next_to_agent", by_agent),
        ("alone", ~by_agent),
    ):
        out[name] = round(float(pref[mask].mean()), 3) if mask.any() else None
        out[f"{name}_share"] = round(float(mask.mean()), 3)
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    print(json.dumps(preferences(args.checkpoint, args.episodes, args.seed)))


if __name__ == "__main__":
    main()
