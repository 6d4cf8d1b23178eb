"""Every env behind env.name implements the batch-env contract of ddfg/envs/base.py, with
the shapes it promises."""

from __future__ import annotations

import numpy as np
import pytest

from ddfg import config as C
from ddfg.envs.base import BatchEnv
from ddfg.envs.registry import env_spec, make_batch_env

ENVS = {
    "hopp": [],
    "pp": [],
    "matrix": ["env.name=matrix"],
    "pursuit": ["env.name=pursuit"],
}


@pytest.mark.parametrize("name", sorted(ENVS))
def test_env_follows_the_batch_env_contract(name):
    overrides = ENVS[name] if name != "pp" else ["env.name=pp"]
    try:
        cfg = C.load_config(None, overrides)
        env = make_batch_env(cfg.env, 3, 0)
    except (ImportError, ModuleNotFoundError) as e:  # an optional env's package is absent
        pytest.skip(str(e))
    assert isinstance(env, BatchEnv)
    B, N, A = 3, env.n_agents, env.n_actions
    obs, state, avail = env.reset()
    assert obs.shape == (B, N, env.obs_dim) and state.shape == (B, env.state_dim)
    assert avail.shape == (B, N, A) and env.alive().shape == (B, N)
    assert obs.dtype == np.dtype(env.obs_dtype) and state.dtype == np.dtype(env.state_dtype)
    acts = np.stack([[np.flatnonzero(avail[b, i])[0] for i in range(N)] for b in range(B)])
    obs, state, avail, r, term, trunc = env.step(acts)
    assert np.asarray(r).shape == (B,)
    assert np.asarray(term).shape == (B,) and np.asarray(trunc).shape == (B,)
    spec = env_spec(cfg)
    assert (spec.n_agents, spec.n_actions, spec.obs_dim) == (N, A, env.obs_dim)


def test_the_contract_rejects_what_lacks_it():
    class NoStep:
        n_envs = n_agents = n_actions = obs_dim = state_dim = episode_limit = 1
        obs_dtype = state_dtype = np.uint8

        def reset(self, mask=None): ...

        def alive(self): ...

    assert not isinstance(NoStep(), BatchEnv)


def test_the_teams_game_pays_each_team_its_own_relative_overgeneralisation_payoff():
    # the structured game of experiments/log.md §4.5: 9 agents in 3 teams of 3
    import itertools

    from ddfg.envs.matrix_game import BatchMatrixGame

    teams = [[0, 1, 2], [3, 4, 5], [6, 7, 8]]
    env = BatchMatrixGame(1, n_agents=9, n_actions=2, optimum=5, cost=10, teams=teams)

    def brute(u) -> float:
        total = 0.0
        for t in teams:
            k = sum(u[i] == 0 for i in t)
            total += 5.0 if k == 3 else (-10.0 * k if k else 0.0)
        return total

    joint = np.array(list(itertools.product((0, 1), repeat=9)))
    got = BatchMatrixGame(len(joint), n_agents=9, n_actions=2, cost=10, teams=teams).payoff(joint)
    np.testing.assert_array_equal(got, [brute(u) for u in joint])
    assert got.max() == 15 and brute([1] * 9) == 0
    env.reset()
    assert env.step(np.zeros((1, 9), dtype=np.int64))[3][0] == 15
    with pytest.raises(ValueError, match=r"team \[0, 0\]: needs distinct agents"):
        BatchMatrixGame(1, n_agents=9, teams=[[0, 0]])
    with pytest.raises(ValueError, match="not both"):
        BatchMatrixGame(1, n_agents=9, team=[0], teams=[[1]])
