"""Config overrides and builders shared by the algorithm tests: tiny HO-PP batches, losses
going down on a fixed batch, tiny local runs on HO-PP and on the matrix game."""

from __future__ import annotations

import numpy as np
import torch

from ddfg import config as C
from ddfg.algos import build
from ddfg.envs.registry import env_spec, make_batch_env
from ddfg.records import read_jsonl
from ddfg.rollout import ActorWorker
from launch.local import greedy_first_actions, train_local
from learner.replay import EpisodeReplay

# a 5x5 HO-PP with 3 agents and 2 prey, 20 steps
HOPP3 = ["env.grid_size=5", "env.n_agents=3", "env.n_prey=2", "env.max_steps=20"]
# tiny HO-PP with 4 agents and a 16-episode replay
TINY = [
    "env.grid_size=5",
    "env.n_agents=4",
    "env.n_prey=2",
    "env.max_steps=20",
    "replay.q_episodes=16",
]
# tiny HO-PP with 3 agents and a 16-episode replay
TINY3 = [*HOPP3, "replay.q_episodes=16"]
# a short local training run: 2000 env steps, two evaluations
TRAIN = [
    "run.mode=local",
    "run.envs_per_actor=4",
    "eval.every_env_steps=1000",
    "eval.episodes=2",
    "run.progress=false",
    "run.total_env_steps=2000",
    "metrics.port=0",
]
LOCAL_HOPP = [*HOPP3, *TRAIN]
# local runs of the one-step three-agent matrix game (see matrix_game)
MATRIX_RUN = [
    "run.mode=local",
    "env.name=matrix",
    "run.envs_per_actor=16",
    "eval.episodes=4",
    "replay.q_episodes=500",
    "replay.updates_per_round=4",  # one-step episodes: DDFG's HO-PP ratio (8) only costs time
    "run.progress=false",
    "metrics.port=0",
]


def matrix_game(steps: int, anneal: int, *extra: str) -> list[str]:
    """Overrides for a local matrix-game run of `steps` env steps, evaluated every steps/2."""
    return [
        *MATRIX_RUN,
        f"run.total_env_steps={steps}",
        f"eval.every_env_steps={steps // 2}",
        f"algo.epsilon_anneal_steps={anneal}",
        *extra,
    ]


MATRIX = matrix_game(400, 300)


def random_batch(cfg, algo, n: int = 8, seed: int = 0, store_logp: bool = False):
    """n random-policy episodes (epsilon 1) of cfg's env, acted on by algo's policy, as a batch."""
    worker = ActorWorker(
        make_batch_env(cfg.env, n, seed), algo.make_policy(), epsilon=1.0, seed=seed
    )
    replay = EpisodeReplay(2 * n, env_spec(cfg), algo.n_factors, store_logp=store_logp)
    while len(replay) < n:
        for ep in worker.step():
            replay.insert(ep)
    return replay.latest(n)


def tiny_batch(cfg, n: int = 8, store_logp: bool = False):
    """An algorithm built from cfg and n random-policy episodes acted on by its policy."""
    algo = build(cfg, env_spec(cfg))
    return algo, random_batch(cfg, algo, n, store_logp=store_logp)


def losses_go_down(cfg, steps: int = 60):
    """Train on one fixed tiny batch; the TD loss at least halves and stays finite."""
    torch.manual_seed(0)
    algo, batch = tiny_batch(cfg)
    first = algo.update(batch)
    for _ in range(steps):
        last = algo.update(batch)
    assert np.isfinite(last["grad_norm_q"])
    assert last["loss_q"] < 0.5 * first["loss_q"]
    return algo, batch, first, last


def train_tiny_hopp(tmp_path, name, *extra):
    """A short local run of algorithm `name` on tiny HO-PP trains, evaluates, logs finite losses."""
    cfg = C.load_config(None, LOCAL_HOPP + [f"algo.name={name}", f"run.dir={tmp_path}", *extra])
    train_local(cfg)
    lines = read_jsonl(tmp_path / "metrics.jsonl")
    assert lines[-1]["env_steps"] >= 2000 and lines[-1]["updates"] > 0
    assert any("test_return_mean" in r for r in lines)
    assert all(np.isfinite(r["loss_q"]) for r in lines if "loss_q" in r)
    return lines


def play_matrix_game(tmp_path, name, *extra):
    """The one-step three-agent relative-overgeneralisation game runs (no claim on who wins)."""
    cfg = C.load_config(None, MATRIX + [f"algo.name={name}", f"run.dir={tmp_path}", *extra])
    res = train_local(cfg)
    assert np.isfinite(res["test_return_mean"])
    assert read_jsonl(tmp_path / "metrics.jsonl")[-1]["updates"] > 0
    return res


def greedy_joint_action(run_dir) -> tuple[int, ...]:
    """The greedy first-step joint action of a run directory's latest checkpoint."""
    return greedy_first_actions(run_dir / "checkpoints" / "latest.pt")
