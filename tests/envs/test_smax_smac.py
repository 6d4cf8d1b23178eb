"""SMAX (extra [smax]: jax + jaxmarl) and SMAC (oxwhirl's smac + StarCraft II).

The SMAX tests run where the extra is installed; the SMAC ones only where the game is
(otherwise they are skipped with the reason). Without either, the registry's refusal is
checked: a clear error naming what is missing.
"""

from __future__ import annotations

import importlib.util
import math
import sys

import numpy as np
import pytest

from ddfg.config import load_config
from ddfg.envs.pettingzoo_adapter import EnvAdapterError
from ddfg.envs.registry import make_batch_env
from ddfg.envs.smac import smac_unavailable
from ddfg.spec import EnvSpec

HAVE_JAXMARL = all(importlib.util.find_spec(m) is not None for m in ("jax", "jaxmarl"))
SMAX_SKIP = "jax/jaxmarl are not installed (pip install 'ddfg[smax]')"
SMAC_WHY = smac_unavailable()


# --- SMAX ------------------------------------------------------------------------------------


def test_smax_without_jaxmarl_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "jaxmarl", None)  # as if not installed (CI has it)
    why = r"needs jax and jaxmarl .*ddfg\[smax\].*: jax(marl)? is not installed"
    with pytest.raises(EnvAdapterError, match=why):
        make_batch_env(load_config(None, ["env.name=smax"]).env, 1, 0)


def smax(seed=0):
    """4 envs of 3m, 20 steps: one configuration and batch size throughout, as in the
    training test, so that jax compiles once per test process."""
    from ddfg.envs.smax import BatchSMAX

    return BatchSMAX(4, seeds=seed, map_name="3m", max_steps=20)


@pytest.mark.skipif(not HAVE_JAXMARL, reason=SMAX_SKIP)
def test_smax_maps_of_the_paper():
    from ddfg.envs.smax import scenario

    for name, (allies, enemies) in {"3s5z": (8, 8), "5m_vs_6m": (5, 6), "8m_vs_9m": (8, 9)}.items():
        sc = scenario(name)
        assert (sc.num_allies, sc.num_enemies) == (allies, enemies)
    with pytest.raises(ValueError, match="colossus"):
        scenario("1c3s5z")
    with pytest.raises(ValueError, match="medivac"):
        scenario("MMM2")
    with pytest.raises(ValueError, match="no map 'nope'"):
        scenario("nope")


@pytest.mark.skipif(not HAVE_JAXMARL, reason=SMAX_SKIP)
def test_smax_batch_interface_masks_alive_and_win_rate():
    env = smax()
    spec = EnvSpec.of(env)
    assert (spec.n_agents, spec.n_actions, spec.episode_limit) == (3, 3 + 5, 20)
    obs, state, avail = env.reset()
    assert obs.shape == (4, 3, env.obs_dim) and state.shape == (4, env.state_dim)
    assert avail[:, :, :5].all() and env.alive().all()  # moves and stop while alive
    rng = np.random.default_rng(0)
    ended = np.zeros(4, bool)
    length = np.zeros(4, int)
    for _ in range(45):
        acts = (rng.random(avail.shape) * avail).argmax(-1)
        obs, state, avail, r, term, trunc = env.step(acts)
        length += 1
        assert np.isfinite(obs).all() and np.isfinite(r).all()
        dead = ~env.alive()
        # a dead ally can only stop (action 4)
        assert (avail[dead] == np.eye(8, dtype=np.uint8)[4]).all()
        # a battle that is not over is truncated at the step limit, never later
        np.testing.assert_array_equal(trunc, ~term & (length >= 20))
        done = term | trunc
        ended |= done
        if done.any():
            won = env.episode_metrics["battle_won"][done]
            assert set(won.tolist()) <= {0.0, 1.0}
            assert not won[trunc[done]].any()  # a time-out is never a win
            with pytest.raises(RuntimeError, match="has finished"):
                env.step(acts)
            obs, state, avail = env.reset(done)
            length[done] = 0
    assert ended.all()


@pytest.mark.skipif(not HAVE_JAXMARL, reason=SMAX_SKIP)
def test_smax_state_lies_in_unit_range_like_smacs():
    """SMAX's world state has positions in map units and unit types as integers; the mixers'
    hypernetworks read it (QMIX diverged on the raw one): every entry in [0, 1], the
    positions still spread over the map."""
    env = smax()
    rng = np.random.default_rng(1)
    obs, state, avail = env.reset()
    states = [state]
    for _ in range(40):
        obs, state, avail, r, term, trunc = env.step((rng.random(avail.shape) * avail).argmax(-1))
        states.append(state)
        if (term | trunc).any():
            obs, state, avail = env.reset(term | trunc)
            states.append(state)
    states = np.concatenate(states)
    assert states.min() >= 0.0 and states.max() <= 1.0
    # 3m: 6 units x 10 features (health, x, y, cooldown, 6 type bits), teams, types
    xs = states[:, 1 : 6 * 10 : 10]
    assert 0.1 < xs[xs > 0].mean() < 0.9 and xs[xs > 0].std() > 0.005
    assert set(np.unique(states[:, -6:])) <= {0.0, 1.0 / 5, 2.0 / 5, 3.0 / 5, 4.0 / 5, 1.0}


@pytest.mark.skipif(not HAVE_JAXMARL, reason=SMAX_SKIP)
def test_smax_seeding_is_deterministic():
    def run(seed):
        env = smax(seed=seed)
        obs, _, avail = env.reset()
        out = [obs]
        for _ in range(5):
            obs, *_ = env.step(np.full((4, 3), 4))  # everyone stops
            out.append(obs)
        return np.stack(out)

    a = run(3)
    np.testing.assert_array_equal(a, run(3))
    np.testing.assert_array_equal(a[:, 1], run(4)[:, 0])
    assert not np.array_equal(a, run(5))


@pytest.mark.skipif(not HAVE_JAXMARL, reason=SMAX_SKIP)
def test_smax_batch_sizes_share_one_compile_and_step_alike():
    """Batches of 3 and 5 envs (an eval env beside an actors' env) run on one compile of
    SMAX's step (the batch is padded), give B rows, and their shared envs the same steps."""
    from ddfg.envs.smax import BatchSMAX, padded_size

    assert [padded_size(b) for b in (1, 3, 8, 9, 16, 17)] == [8, 8, 8, 16, 16, 24]
    envs = [smax(seed=2), BatchSMAX(3, seeds=2, map_name="3m", max_steps=20)]
    envs.append(BatchSMAX(5, seeds=2, map_name="3m", max_steps=20))
    outs = [env.reset() for env in envs]
    rng = np.random.default_rng(1)
    for _ in range(25):
        avail = outs[0][2][:3] & outs[1][2] & outs[2][2][:3]
        acts = (rng.random(avail.shape) * avail).argmax(-1)  # available in every env 0..2
        outs = [env.step(np.concatenate([acts, np.full((env.n_envs - 3, 3), 4)])) for env in envs]
        for out, env in zip(outs, envs):
            assert [len(x) for x in out] == [env.n_envs] * 6
        for a, b in zip(outs[1], outs[2]):
            np.testing.assert_array_equal(a, b[:3])
        done = [out[4] | out[5] for out in outs]
        outs = [env.reset(d) if d.any() else out[:3] for env, d, out in zip(envs, done, outs)]
    assert envs[0]._step._cache_size() == 1  # one compiled step for sizes 3, 4 and 5


def test_smax_compile_cache_dir_setting():
    from ddfg.envs.smax import compile_cache_dir

    assert compile_cache_dir({"DDFG_JAX_CACHE": "/x/jax"}) == "/x/jax"
    for off in ("off", "0", "", "false"):
        assert compile_cache_dir({"DDFG_JAX_CACHE": off}) is None
    assert compile_cache_dir({"XDG_CACHE_HOME": "/c"}) == "/c/ddfg/jax"
    assert compile_cache_dir({}).endswith("/.cache/ddfg/jax")


@pytest.mark.skipif(not HAVE_JAXMARL, reason=SMAX_SKIP)
def test_smax_short_ddfg_training_run(tmp_path):
    from ddfg.records import read_jsonl
    from launch.local import train_local

    cfg = load_config(
        None,
        [
            "run.mode=local",
            "run.progress=false",
            "run.envs_per_actor=4",
            "metrics.port=0",
            "env.name=smax",
            "env.kwargs={map_name: 3m}",
            "env.max_steps=20",
            "run.total_env_steps=1000",
            "eval.every_env_steps=1000",
            "eval.episodes=4",
            "algo.n_factors=1",
            "replay.batch_episodes=4",
            "replay.updates_per_round=1",
            "algo.ppo_epochs=2",
            f"run.dir={tmp_path}",
        ],
    )
    res = train_local(cfg)
    assert math.isfinite(res["test_return_mean"])
    end = read_jsonl(tmp_path / "metrics.jsonl")[-1]
    assert end["env_steps"] >= 1000 and end["updates"] > 0


# --- SMAC ------------------------------------------------------------------------------------


@pytest.mark.skipif(SMAC_WHY is None, reason="SMAC is available: the SMAC test below runs")
def test_smac_without_the_game_is_a_clear_error():
    with pytest.raises(EnvAdapterError, match="env.name=smac cannot run: "):
        make_batch_env(load_config(None, ["env.name=smac"]).env, 1, 0)


@pytest.mark.skipif(SMAC_WHY is not None, reason=f"SMAC cannot run here: {SMAC_WHY}")
def test_smac_batch_interface_on_3m():
    cfg = load_config(None, ["env.name=smac", "env.kwargs={map_name: 3m}"])
    env = make_batch_env(cfg.env, 2, 0)
    try:
        spec = EnvSpec.of(env)
        assert spec.n_agents == 3 and spec.episode_limit > 0
        obs, state, avail = env.reset()
        assert obs.shape == (2, 3, spec.obs_dim) and state.shape == (2, spec.state_dim)
        rng = np.random.default_rng(0)
        done = np.zeros(2, bool)
        for _ in range(spec.episode_limit):
            acts = (rng.random(avail.shape) * avail).argmax(-1)
            obs, state, avail, r, term, trunc = env.step(acts)
            dead = ~env.alive()
            assert (avail[dead][:, 1:] == 0).all()
            done |= term | trunc
            if (term | trunc).any():
                won = env.episode_metrics["battle_won"][term | trunc]
                assert set(won.tolist()) <= {0.0, 1.0}
                break
        assert done.any()
    finally:
        env.close()
