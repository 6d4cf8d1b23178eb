"""Which agents a trained graph policy prefers, on HO-PP: over greedy episodes of one
checkpoint, each agent's preference N x mean_j p_ij (1 = uniform; the mean of its factors'
first-draw probabilities) grouped by where it stands: next to a live prey (within one cell,
where catch is available) or not, and with another agent within one cell or not
(experiments/log.md §4.17).

    python -m experiments.probes.graph_preferences runs/X/checkpoints/latest.pt [--episodes 20]

Prints one JSON line: the mean preference in each group and the share of agent-steps in it.
"""

from __future__ import annotations

import json

import numpy as np
import torch

from ddfg.rollout import evaluate_policy
from experiments.probes.common import eval_env, hook_graph, load_algo, probe_parser


def neighbours(agent_pos: np.ndarray, prey_pos: np.ndarray, prey_alive: np.ndarray):
    """agent_pos [B, N, 2], prey_pos [B, P, 2], prey_alive [B, P] -> (next to a live prey,
    next to another agent): bool [B, N] each (Chebyshev distance 1)."""
    to_prey = np.abs(agent_pos[:, :, None] - prey_pos[:, None]).max(-1)  # [B, N, P]
    by_prey = ((to_prey == 1) & prey_alive[:, None]).any(-1)
    to_agent = np.abs(agent_pos[:, :, None] - agent_pos[:, None]).max(-1)  # [B, N, N]
    return by_prey, (to_agent == 1).any(-1)


def preferences(checkpoint: str, episodes: int, seed: int = 0) -> dict:
    _, cfg, algo = load_algo(checkpoint, {"eval": {"graph": "sample"}})
    env = eval_env(cfg, episodes, seed)
    if not hasattr(env, "agent_positions"):
        raise SystemExit("needs a grid env (agent_positions, prey_positions)")
    policy = algo.make_policy()
    if policy.graph is None:
        raise SystemExit("the checkpoint has no graph policy")
    rows = []

    def record(own, h, state, alive, *, greedy, generator=None):
        pref = policy.graph_probs(h, state, alive).mean(-1) * h.shape[1]  # [B, N]
        by_prey, by_agent = neighbours(env.agent_positions, env.prey_positions, env.prey_alive)
        rows.append((pref.numpy(), by_prey, by_agent))
        return own(h, state, alive, greedy=greedy, generator=generator)

    hook_graph(policy, env, record)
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
    p = probe_parser(__doc__, episodes=20, seed=0)
    args = p.parse_args(argv)
    print(json.dumps(preferences(args.checkpoint, args.episodes, args.seed)))


if __name__ == "__main__":
    main()
