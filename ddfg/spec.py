"""What the algorithm and the service need to know about an environment."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EnvSpec:
    n_agents: int
    n_actions: int
    obs_dim: int
    state_dim: int
    episode_limit: int
    obs_dtype: str = "uint8"
    state_dtype: str = "uint8"
    agent_state_features: int = 0
    """F > 0: the state ends with F features per agent (N x F entries, agent order) that the
    graph policy reads beside each agent's hidden state (HO-PP's ``state_positions``)."""

    @classmethod
    def of(cls, env) -> EnvSpec:
        """Spec of a batch env (a ``ddfg.envs.base.BatchEnv``)."""
        return cls(
            n_agents=int(env.n_agents),
            n_actions=int(env.n_actions),
            obs_dim=int(env.obs_dim),
            state_dim=int(env.state_dim),
            episode_limit=int(env.episode_limit),
            obs_dtype=np.dtype(env.obs_dtype).name,
            state_dtype=np.dtype(env.state_dtype).name,
            agent_state_features=int(getattr(env, "agent_state_features", 0)),
        )
