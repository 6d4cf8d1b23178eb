"""The four named real envs (pursuit, mpe_spread, lbf, rware): their batch interface, and a
short DDFG local training run on each that writes metrics with updates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ddfg.config import load_config
from ddfg.envs.registry import make_batch_env
from ddfg.records import read_jsonl
from ddfg.spec import EnvSpec
from launch.local import train_local

NEEDS = {  # env.name -> (module to import, why it is missing)
    "pursuit": ("pygame", "pettingzoo[sisl] (extra 'envs') is not installed"),
    "mpe_spread": ("mpe2", "mpe2 (extra 'envs') is not installed"),
    "lbf": ("lbforaging", "lbforaging (extra 'envs') is not installed"),
    "rware": ("rware", "rware (extra 'envs') is not installed"),
}
SPECS = {  # env.name -> (N, A, O, S) with the named config's defaults
    "pursuit": (8, 5, 147, 768),
    "mpe_spread": (3, 5, 18, 54),
    "lbf": (3, 6, 15, 45),
    "rware": (2, 5, 71, 142),
}


def needs(name: str) -> None:
    module, why = NEEDS[name]
    pytest.importorskip(module, reason=why)


def rollout(env, steps: int, first: int = 0):
    """Random available actions (env i draws from generator first + i); returns per-step
    (obs, reward, term, trunc) and the finished episodes' returns."""
    rngs = [np.random.default_rng(first + i) for i in range(env.n_envs)]
    obs, state, avail = env.reset()
    out, returns, ret = [], [], np.zeros(env.n_envs)
    for _ in range(steps):
        acts = np.stack([(g.random(a.shape) * a).argmax(-1) for g, a in zip(rngs, avail)])
        obs, state, avail, r, term, trunc = env.step(acts)
        assert np.isfinite(obs).all() and np.isfinite(state).all() and np.isfinite(r).all()
        assert avail.any(-1).all()  # every agent has an action, dead ones the no-op
        out.append((obs.copy(), r.copy(), term.copy(), trunc.copy()))
        ret += r
        done = term | trunc
        if done.any():
            returns += ret[done].tolist()
            ret[done] = 0
            obs, state, avail = env.reset(done)
    return out, returns


@pytest.mark.parametrize("name", list(SPECS))
def test_named_env_batch_interface_and_seeding(name):
    needs(name)
    cfg = load_config(None, [f"env.name={name}", "env.max_steps=10"])
    env = make_batch_env(cfg.env, 3, 0)
    spec = EnvSpec.of(env)
    assert (spec.n_agents, spec.n_actions, spec.obs_dim, spec.state_dim) == SPECS[name]
    assert spec.episode_limit == 10 and spec.obs_dtype == "float32"
    a, _ = rollout(env, 25)
    # episodes end at the limit as truncations (random play rarely terminates these)
    assert any(t.any() for _, _, _, t in a)
    b, _ = rollout(make_batch_env(cfg.env, 3, 0), 25)
    for (oa, ra, ta, ua), (ob, rb, tb, ub) in zip(a, b):
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(ta | ua, tb | ub)
    c, _ = rollout(make_batch_env(cfg.env, 3, 1), 25, first=1)
    # env 1 of the seed-0 batch is env 0 of the seed-1 batch
    for (oa, *_), (oc, *_) in zip(a, c):
        np.testing.assert_array_equal(oa[1], oc[0])


def test_lbf_masks_are_its_valid_moves_and_timeouts_truncate():
    needs("lbf")
    cfg = load_config(None, ["env.name=lbf", "env.max_steps=6"])
    env = make_batch_env(cfg.env, 2, 0)
    _, _, avail = env.reset()
    inner = env.envs[0].env  # TupleParallelEnv -> ForagingEnv
    for k, p in enumerate(inner.players):
        want = np.zeros(6, np.uint8)
        for act in inner._valid_actions[p]:
            want[act.value] = 1
        np.testing.assert_array_equal(avail[0, k], want)
    assert inner.force_coop and len(inner.players) == 3
    for _ in range(6):
        *_, term, trunc = env.step(np.zeros((2, 3), np.int64))
    # lbforaging reports its time limit as terminated=True: here it is a truncation
    assert trunc.all() and not term.any()


def test_gym_tuple_env_through_the_pettingzoo_factory():
    needs("rware")
    cfg = load_config(
        None,
        [
            "env.name=pettingzoo",
            "env.factory=rware.warehouse:Warehouse",
            "env.max_steps=4",
            "env.kwargs={column_height: 8, shelf_rows: 1, shelf_columns: 3, "
            "n_agents: 2, msg_bits: 0, sensor_range: 1, request_queue_size: 2, "
            "max_inactivity_steps: null, max_steps: 4, reward_type: 1}",
        ],
    )
    env = make_batch_env(cfg.env, 2, 0)
    assert env.team_reward == "sum"  # individual delivery rewards add up to the team's
    named = make_batch_env(load_config(None, ["env.name=rware", "env.max_steps=4"]).env, 2, 0)
    np.testing.assert_array_equal(env.reset()[0], named.reset()[0])
    for _ in range(4):
        *_, term, trunc = env.step(np.zeros((2, 2), np.int64))
    assert trunc.all() and not term.any()


def test_rware_resets_in_two_threads_keep_their_agent_ids(monkeypatch):
    """rware numbers agents with a class-level counter that reset() zeroes: the training
    envs and the background evaluation's reset in two threads of one process (local mode).
    A pause inside each agent's construction makes the two resets interleave wherever they
    can; the adapter's reset lock keeps every env's agents numbered 1..N."""
    needs("rware")
    import threading
    import time

    from rware import warehouse

    init = warehouse.Agent.__init__

    def slow_init(self, *args, **kwargs):
        time.sleep(0.002)  # a thread switch here, between two counter steps
        init(self, *args, **kwargs)

    monkeypatch.setattr(warehouse.Agent, "__init__", slow_init)
    cfg = load_config(None, ["env.name=rware", "env.max_steps=4"]).env
    envs = [make_batch_env(cfg, 1, seed) for seed in (0, 1)]
    errors = []

    def resets(env):
        try:
            for _ in range(20):
                env.reset()
        except Exception as e:  # an id past the agent count: IndexError inside rware
            errors.append(e)

    threads = [threading.Thread(target=resets, args=(env,)) for env in envs]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not errors, errors[0]


TRAIN = [
    "run.mode=local",
    "run.progress=false",
    "run.envs_per_actor=4",
    "metrics.port=0",
    "eval.episodes=2",
    "checkpoint.every_s=600",
    "algo.n_factors=3",
    "replay.batch_episodes=4",
    "replay.update_every_episodes=4",
    "replay.updates_per_round=1",
    "algo.ppo_epochs=2",
    "algo.hidden_dim=32",
]
RUNS = {  # env.name -> extra overrides (short episodes so several finish)
    "pursuit": ["env.max_steps=25", "run.total_env_steps=1000", "eval.every_env_steps=1000"],
    "mpe_spread": ["run.total_env_steps=2000", "eval.every_env_steps=1000"],
    "lbf": ["env.max_steps=25", "run.total_env_steps=2000", "eval.every_env_steps=1000"],
    "rware": ["env.max_steps=50", "run.total_env_steps=2000", "eval.every_env_steps=1000"],
}


@pytest.mark.parametrize("name", list(RUNS))
def test_short_ddfg_training_run(name, tmp_path):
    needs(name)
    cfg = load_config(None, TRAIN + RUNS[name] + [f"env.name={name}", f"run.dir={tmp_path}"])
    res = train_local(cfg)
    assert math.isfinite(res["test_return_mean"])
    lines = read_jsonl(tmp_path / "metrics.jsonl")
    end = lines[-1]
    assert end["env_steps"] >= cfg.run.total_env_steps and end["updates"] > 0
    assert end.get("rejected", 0) == 0
    assert [r for r in lines if "test_return_mean" in r]
    trained = [r for r in lines if "loss_q" in r]
    assert trained and all(math.isfinite(r["loss_q"]) for r in trained)


def test_missing_package_is_named():
    """Without its package a named env says which module is missing and which extra to
    install (checked in a fresh interpreter where importing pygame / lbforaging fails)."""
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['pygame'] = None; sys.modules['lbforaging'] = None\n"
        "from ddfg.config import load_config\n"
        "from ddfg.envs.registry import make_batch_env\n"
        "for name in ('pursuit', 'lbf'):\n"
        "    try:\n"
        "        make_batch_env(load_config(None, [f'env.name={name}']).env, 1, 0)\n"
        "    except ValueError as e:\n"
        "        print(e)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    ).stdout.splitlines()
    assert len(out) == 2, out
    assert "env.name=pursuit" in out[0] and "pygame" in out[0] and "ddfg[envs]" in out[0]
    assert "env.name=lbf" in out[1] and "lbforaging" in out[1]
