"""The PettingZoo adapter (``BatchParallelEnv``) on a tiny ParallelEnv defined here, on a real
one (pursuit), and the errors bad input gets."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ddfg.config import load_config
from ddfg.envs.pettingzoo_adapter import BatchParallelEnv, EnvAdapterError, load_factory
from ddfg.envs.registry import make_batch_env
from ddfg.spec import EnvSpec

FACTORY = "tests.envs.test_pettingzoo_adapter:TinyEnv"


class TinyEnv(ParallelEnv):
    """Three heterogeneous agents.

    a: Dict obs {"observation": Box(2, 3), "action_mask"}, Discrete(4); action 3 ends the
       episode for everyone (a termination); its mask hides action 2 on odd steps.
    b: Box(5) obs, Discrete(2); it terminates (leaves) after ``b_leaves`` steps.
    c: Dict obs {"pos": Box(2), "flag": Discrete(3)}, Discrete(3), its mask in infos
       (action 1 never available).
    Every agent gets ``team`` each step (plus ``bonus`` for agent c); after ``length`` steps
    everyone left is truncated. Observations draw from the env's seeded generator. The state
    counts the resets: some envs' resets depend on the last episode (lbforaging's do), so
    the adapter must reset each copy exactly as often as a single env would be.
    The env raises if an agent that left is sent an action.
    """

    metadata = {"name": "tiny_v0"}

    def __init__(
        self,
        length=6,
        b_leaves=2,
        has_state=True,
        team=1.0,
        bonus=0.0,
        b_action_space=None,
        no_agents=False,
    ):
        self.possible_agents = ["a", "b", "c"]
        self.length, self.b_leaves, self.has_state = length, b_leaves, has_state
        self.team, self.bonus, self.no_agents = team, bonus, no_agents
        self._obs_spaces = {
            "a": spaces.Dict(
                {
                    "observation": spaces.Box(-1, 1, (2, 3)),
                    "action_mask": spaces.Box(0, 1, (4,), np.int8),
                }
            ),
            "b": spaces.Box(-1, 1, (5,)),
            "c": spaces.Dict({"pos": spaces.Box(-1, 1, (2,)), "flag": spaces.Discrete(3)}),
        }
        self._act_spaces = {
            "a": spaces.Discrete(4),
            "b": b_action_space or spaces.Discrete(2),
            "c": spaces.Discrete(3),
        }
        self.rng = np.random.default_rng()
        self.agents = []
        self.t = self.resets = 0

    def observation_space(self, agent):
        return self._obs_spaces[agent]

    def action_space(self, agent):
        return self._act_spaces[agent]

    def _obs(self):
        mask_a = np.array([1, 1, self.t % 2 == 0, 1], np.int8)
        o = {
            "a": {
                "observation": self.rng.uniform(-1, 1, (2, 3)).astype(np.float32),
                "action_mask": mask_a,
            },
            "b": self.rng.uniform(-1, 1, 5).astype(np.float32),
            "c": {"pos": self.rng.uniform(-1, 1, 2).astype(np.float32), "flag": self.t % 3},
        }
        infos = {a: {} for a in self.agents}
        if "c" in self.agents:
            infos["c"] = {"action_mask": np.array([1, 0, 1], np.int8)}
        return {a: o[a] for a in self.agents}, infos

    def reset(self, seed=None, options=None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.t = 0
        self.resets += 1
        self.agents = [] if self.no_agents else list(self.possible_agents)
        return self._obs()

    def step(self, actions):
        assert set(actions) == set(self.agents), (actions, self.agents)
        acting = list(self.agents)
        self.t += 1
        end = actions["a"] == 3
        rewards = {a: self.team + (self.bonus if a == "c" else 0.0) for a in acting}
        terms = {a: bool(end) for a in acting}
        truncs = {a: (not end) and self.t >= self.length for a in acting}
        if "b" in acting and self.t >= self.b_leaves:
            terms["b"] = True
        self.agents = [a for a in acting if not (terms[a] or truncs[a])]
        obs, infos = self._obs()
        # PettingZoo returns the final observation of the agents that just ended
        for a in acting:
            if a not in obs:
                obs[a] = self._last_obs_of(a)
                infos.setdefault(a, {"score": float(self.t)})
        return obs, rewards, terms, truncs, infos

    def _last_obs_of(self, a):
        keep, self.agents = self.agents, [a]
        o, i = self._obs()
        self.agents = keep
        return o[a]

    def state(self):
        if not self.has_state:
            raise NotImplementedError
        return np.array([self.t, len(self.agents), self.resets], np.float32)


def tiny_batch(n=2, seed=0, **kw) -> BatchParallelEnv:
    limit = kw.pop("episode_limit", 50)
    opts = {k: kw.pop(k) for k in ("team_reward", "episode_metrics") if k in kw}
    return BatchParallelEnv(lambda: TinyEnv(**kw), n, seed, episode_limit=limit, **opts)


def test_layout_flattening_masks_and_padding():
    env = tiny_batch()
    assert (env.n_agents, env.n_actions, env.obs_dim) == (3, 4, 6)
    spec = EnvSpec.of(env)
    assert spec.obs_dtype == "float32" and spec.state_dtype == "float32"
    obs, state, avail = env.reset()
    ref = TinyEnv()
    ref_obs, _ = ref.reset(seed=0)
    # a: the Box under "observation", the mask left out
    np.testing.assert_allclose(obs[0, 0], ref_obs["a"]["observation"].reshape(-1))
    # b: 5 values, zero-padded to 6
    np.testing.assert_allclose(obs[0, 1, :5], ref_obs["b"])
    assert obs[0, 1, 5] == 0
    # c: Dict flattened in key order: flag one-hot (3), then pos (2), padded
    np.testing.assert_allclose(obs[0, 2], [1, 0, 0, *ref_obs["c"]["pos"], 0])
    assert obs.dtype == np.float32
    # masks: a from its obs dict (step 0: all), b all of its 2 (padding masked), c from infos
    np.testing.assert_array_equal(avail[0], [[1, 1, 1, 1], [1, 1, 0, 0], [1, 0, 1, 0]])
    assert env.alive().all()
    np.testing.assert_allclose(state, [[0, 3, 1]] * 2)
    # step 1 is odd: a's mask hides action 2
    _, _, avail, *_ = env.step(np.zeros((2, 3), np.int64))
    np.testing.assert_array_equal(avail[:, 0], [[1, 1, 0, 1]] * 2)


def test_agent_that_leaves_is_dead_with_only_the_noop():
    env = tiny_batch(b_leaves=2)
    env.reset()
    env.step(np.zeros((2, 3), np.int64))
    assert env.alive()[:, 1].all()
    obs, state, avail, reward, term, trunc = env.step(np.zeros((2, 3), np.int64))
    alive = env.alive()
    np.testing.assert_array_equal(alive, [[True, False, True]] * 2)
    assert not obs[:, 1].any()
    np.testing.assert_array_equal(avail[:, 1], [[1, 0, 0, 0]] * 2)
    np.testing.assert_allclose(state[:, 1], 2)  # the env's state: two agents left
    assert not (term | trunc).any()
    # b's action (0) is not sent: TinyEnv asserts on the joint action's agents
    env.step(np.array([[1, 0, 2], [0, 0, 0]]))
    assert not env.alive()[:, 1].any()


def test_team_reward_is_the_mean_or_the_sum():
    env = tiny_batch(team=1.0, bonus=3.0)
    env.reset()
    _, _, _, r, *_ = env.step(np.zeros((2, 3), np.int64))
    np.testing.assert_allclose(r, (1 + 1 + 4) / 3)
    _, _, _, r, *_ = env.step(np.zeros((2, 3), np.int64))  # b leaves in this step
    np.testing.assert_allclose(r, 2.0)
    _, _, _, r, *_ = env.step(np.zeros((2, 3), np.int64))  # two agents act
    np.testing.assert_allclose(r, (1 + 4) / 2)
    env = tiny_batch(team=1.0, bonus=3.0, team_reward="sum")
    env.reset()
    _, _, _, r, *_ = env.step(np.zeros((2, 3), np.int64))
    np.testing.assert_allclose(r, 6.0)
    assert r.dtype == np.float32


def test_state_falls_back_to_concatenated_observations():
    env = tiny_batch(has_state=False)
    assert env.state_dim == 3 * 6
    obs, state, _ = env.reset()
    np.testing.assert_array_equal(state, obs.reshape(2, -1))
    obs, state, *_ = env.step(np.zeros((2, 3), np.int64))
    np.testing.assert_array_equal(state, obs.reshape(2, -1))


def test_episode_ends_truncation_termination_and_limit():
    env = tiny_batch(length=4, episode_metrics=("score",))
    env.reset()
    zero = np.zeros((2, 3), np.int64)
    for _ in range(3):
        *_, term, trunc = env.step(zero)
        assert not (term | trunc).any()
    # env 1's agent a ends the episode (termination); env 0 reaches the env's truncation
    obs, _, avail, _, term, trunc = env.step(np.array([[0, 0, 0], [3, 0, 0]]))
    np.testing.assert_array_equal(term, [False, True])
    np.testing.assert_array_equal(trunc, [True, False])
    # the final step keeps the final observation of the agents that acted (a and c)
    np.testing.assert_array_equal(env.alive(), [[True, False, True]] * 2)
    assert obs[:, 0].any() and avail[:, 0].any()
    np.testing.assert_allclose(env.episode_metrics["score"], [4.0, 4.0])
    with pytest.raises(RuntimeError, match="env 0 has finished"):
        env.step(zero)
    # reset only env 1; env 0 still refuses to step
    env.reset(np.array([False, True]))
    with pytest.raises(RuntimeError, match="env 0"):
        env.step(zero)
    env.reset(np.array([True, False]))
    env.step(zero)
    # the adapter's own limit truncates first
    env = tiny_batch(length=10, episode_limit=2)
    env.reset()
    env.step(zero)
    *_, term, trunc = env.step(zero)
    assert trunc.all() and not term.any()


def test_seeding_is_deterministic_per_env():
    def rollout(n, seed, steps=12):
        env = tiny_batch(n=n, seed=seed, length=5)
        obs, state, _ = env.reset()
        out = [np.concatenate([obs.reshape(n, -1), state], 1)]
        for _ in range(steps):
            obs, state, _, _, term, trunc = env.step(np.zeros((n, 3), np.int64))
            out.append(np.concatenate([obs.reshape(n, -1), state], 1))
            if (term | trunc).any():
                obs, state, _ = env.reset(term | trunc)
                out.append(np.concatenate([obs.reshape(n, -1), state], 1))
        return np.stack(out)

    a, b = rollout(3, 7), rollout(3, 7)
    np.testing.assert_array_equal(a, b)
    # env i of a batch seeded s is a single env seeded s + i
    np.testing.assert_array_equal(a[:, 2], rollout(1, 9)[:, 0])
    assert not np.array_equal(a[:, 0], a[:, 1])
    assert not np.array_equal(rollout(3, 8), a)


def test_unavailable_or_bad_actions_are_refused():
    env = tiny_batch()
    env.reset()
    with pytest.raises(ValueError, match="agent 'c': action 1 is not available"):
        env.step(np.array([[0, 0, 1], [0, 0, 0]]))
    with pytest.raises(ValueError, match="agent 'b': action 3"):  # padding of b
        env.step(np.array([[0, 0, 0], [0, 3, 0]]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((2, 2), np.int64))


def test_registry_builds_it_from_env_factory():
    cfg = load_config(
        None,
        [
            "env.name=pettingzoo",
            f"env.factory={FACTORY}",
            "env.max_steps=3",
            "env.kwargs={length: 9, has_state: false, adapter: {team_reward: sum}}",
        ],
    )
    env = make_batch_env(cfg.env, 2, 0)
    assert env.episode_limit == 3 and env.team_reward == "sum" and env.state_dim == 18
    with pytest.raises(ValueError, match="bad env.kwargs"):
        make_batch_env(
            load_config(
                None, ["env.name=pettingzoo", f"env.factory={FACTORY}", "env.kwargs={nope: 1}"]
            ).env,
            1,
            0,
        )


# --- bad input -----------------------------------------------------------------------------


def test_factory_that_does_not_import_names_the_module():
    cfg = load_config(
        None, ["env.name=pettingzoo", "env.factory=no_such_package.envs:parallel_env"]
    )
    with pytest.raises(
        EnvAdapterError,
        match="cannot import module 'no_such_package.envs'.*'no_such_package' is not installed",
    ):
        make_batch_env(cfg.env, 1, 0)
    with pytest.raises(EnvAdapterError, match="has no attribute 'nope'"):
        load_factory("tests.envs.test_pettingzoo_adapter:nope")
    with pytest.raises(EnvAdapterError, match="package.module:function"):
        load_factory("tests.envs.test_pettingzoo_adapter.TinyEnv")
    with pytest.raises(EnvAdapterError, match="needs env.factory"):
        make_batch_env(load_config(None, ["env.name=pettingzoo"]).env, 1, 0)


def test_continuous_action_space_names_agent_and_space():
    box = spaces.Box(-1.0, 1.0, (2,))
    with pytest.raises(EnvAdapterError, match=r"agent 'b' has a continuous action space Box"):
        tiny_batch(b_action_space=box)
    with pytest.raises(EnvAdapterError, match=r"agent 'b' has a non-discrete .*MultiDiscrete"):
        tiny_batch(b_action_space=spaces.MultiDiscrete([2, 2]))


def test_env_whose_agents_never_appear():
    with pytest.raises(EnvAdapterError, match="no agents after reset"):
        tiny_batch(no_agents=True)


def test_aec_env_is_refused_with_a_hint():
    pytest.importorskip("pygame", reason="pettingzoo[sisl] (extra 'envs') is not installed")
    from pettingzoo.sisl.pursuit import pursuit

    with pytest.raises(EnvAdapterError, match="AEC env"):
        BatchParallelEnv(lambda: pursuit.env(), 1, 0, episode_limit=5)


# --- a real env ------------------------------------------------------------------------------


def test_pursuit_through_the_factory_path():
    pytest.importorskip("pygame", reason="pettingzoo[sisl] (extra 'envs') is not installed")
    from pettingzoo.sisl.pursuit import pursuit

    cfg = load_config(
        None,
        [
            "env.name=pettingzoo",
            "env.factory=pettingzoo.sisl.pursuit.pursuit:parallel_env",
            "env.max_steps=5",
            "env.kwargs={max_cycles: 5, n_evaders: 5}",
        ],
    )
    env = make_batch_env(cfg.env, 2, 3)
    assert (env.n_agents, env.n_actions, env.obs_dim, env.state_dim) == (8, 5, 147, 768)
    obs, state, avail = env.reset()
    single = pursuit.parallel_env(max_cycles=5, n_evaders=5)
    ref, _ = single.reset(seed=4)
    np.testing.assert_allclose(obs[1, 0], ref["pursuer_0"].reshape(-1))
    np.testing.assert_allclose(state[1], single.state().reshape(-1))
    assert avail.all()
    for t in range(5):
        *_, term, trunc = env.step(np.full((2, 8), t % 5))
    assert trunc.all() and not term.any()


def test_known_state_dim_skips_the_probe_reset():
    env = BatchParallelEnv(lambda: TinyEnv(), 2, 0, episode_limit=5, state_dim=3)
    assert all(e.resets == 0 for e in env.envs)  # nothing reset (SMAC: no game started)
    _, state, _ = env.reset()
    np.testing.assert_allclose(state, [[0, 3, 1]] * 2)
    empty = BatchParallelEnv(lambda: TinyEnv(no_agents=True), 1, 0, episode_limit=5, state_dim=3)
    with pytest.raises(EnvAdapterError, match="no agents after reset"):
        empty.reset()


def test_evaluation_reports_env_episode_metrics_as_test_means():
    # the score info is the step count at the episode's end, i.e. the episode's length
    from ddfg.algos import build
    from ddfg.rollout import evaluate_policy
    from ddfg.spec import EnvSpec

    cfg = load_config(
        None,
        [
            "env.name=pettingzoo",
            f"env.factory={FACTORY}",
            "env.max_steps=6",
            "algo.n_factors=2",
            "env.kwargs={length: 4, adapter: {episode_metrics: [score]}}",
        ],
    )
    env = make_batch_env(cfg.env, 3, 0)
    policy = build(cfg, EnvSpec.of(env)).make_policy()
    res = evaluate_policy(env, policy, 3, seed=0)
    assert res["test_score_mean"] == pytest.approx(res["test_length_mean"])
    assert 1 <= res["test_score_mean"] <= 4


def test_cli_train_with_a_bad_factory_names_it_and_leaves_no_run_dir(tmp_path):
    import subprocess
    import sys

    run_dir = tmp_path / "run"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "launch.cli",
            "train",
            "run.mode=local",
            "env.name=pettingzoo",
            "env.factory=no_such_package.envs:parallel_env",
            f"run.dir={run_dir}",
            "run.progress=false",
            "metrics.port=0",  # not the default's 9100: another test may hold it
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode != 0
    assert "no_such_package" in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert not run_dir.exists()
