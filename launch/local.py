"""Run directories and the local (single-process) training loop.

Local mode wires one ``ActorWorker`` and one ``Learner`` through ``LocalChannel``, a seam
shaped like the transport the distributed service uses (episodes go one way, weights the
other), so the objects that the service spreads over processes are the ones tested here.
"""

from __future__ import annotations

import collections
import time
from pathlib import Path

import torch
import yaml

from actors.sync import apply_weights, decode_weights, episode_bytes, expected_shapes
from ddfg import config as C
from ddfg.envs.registry import env_spec, make_batch_env
from ddfg.rollout import make_actor
from learner.loop import EVAL_SEED_OFFSET, LearnerLoop, check_checkpoint_config  # noqa: F401


class RunDirError(ValueError):
    """The run directory cannot be used as asked (exists without --resume, or is missing)."""


def prepare_run(cfg: C.Config, *, resume: bool, config_file=None, overrides=None) -> C.Config:
    """Create (or reopen with ``resume``) the run directory; returns the run's config.

    A new run refuses an existing run directory; a resumed run takes the stored config and
    accepts only changes to ``RESUMABLE_KEYS`` (a longer budget, more actors, ...).
    """
    cfg = C.finalize(cfg)
    run_dir = Path(cfg.run.dir)
    stored = run_dir / "config.yaml"
    if not resume:
        if stored.exists() or (run_dir / "checkpoints").exists():
            raise RunDirError(
                f"run directory {run_dir} already holds a run; pass --resume to "
                "continue it or choose a new run.dir"
            )
        run_dir.mkdir(parents=True, exist_ok=True)
        stored.write_text(C.dump(cfg))
        return cfg
    if not stored.exists():
        raise RunDirError(f"--resume: no run in {run_dir} (no config.yaml)")
    old = yaml.safe_load(stored.read_text())
    # The stored config is the base (keys it predates filled as it ran); the file and
    # overrides given now go on top.
    merged = C.with_defaults(old)
    if config_file:
        merged = C._merge(merged, C._read_yaml(Path(config_file)))
    if overrides:
        merged = C._merge(merged, C.parse_overrides(list(overrides)))
    new = C.from_dict(merged)
    changed = [
        k for k in C.config_diff(C.with_defaults(old), new.to_dict()) if k not in C.RESUMABLE_KEYS
    ]
    if changed:
        raise RunDirError(
            f"--resume with another config: {', '.join(changed)} differ from "
            f"{stored}; start a new run.dir instead"
        )
    stored.write_text(C.dump(new))
    return new


class LocalChannel:
    """In-process stand-in for the transport: encoded episodes one way, encoded weights the
    other, so local mode exercises the same codec and validation as the service."""

    def __init__(self):
        self.episodes: collections.deque[bytes] = collections.deque()
        self.weights: bytes | None = None

    def put_episode(self, data: bytes) -> None:
        self.episodes.append(data)

    def drain(self):
        while self.episodes:
            yield self.episodes.popleft()

    def publish_weights(self, data: bytes) -> None:
        self.weights = data


def train_local(
    cfg: C.Config,
    *,
    resume: bool = False,
    config_file=None,
    overrides=None,
    max_wall_s: float | None = None,
    prepared: bool = False,
) -> dict:
    """Train in one process until ``run.total_env_steps``; returns the last eval record.
    ``prepared``: the caller already ran ``prepare_run`` (the CLI does)."""
    if not prepared:
        cfg = prepare_run(cfg, resume=resume, config_file=config_file, overrides=overrides)
    torch.set_num_threads(cfg.run.torch_threads)
    channel = LocalChannel()
    loop = LearnerLoop(cfg, env_spec(cfg), resume=resume, publish=channel.publish_weights)
    incarnation = int(loop.extra_state.get("actor_incarnation", -1)) + 1
    actor = make_actor(cfg, loop.learner.algo.make_policy(), actor_id=0, incarnation=incarnation)
    expected = expected_shapes(actor.policy)
    apply_weights(actor, decode_weights(loop.latest_weights, cfg.run.id, expected))
    sender = "actor/0"
    from launch.processes import progress_line

    bar = progress_line(cfg, loop.learner.env_steps, actors=1)
    t0 = last_report = time.perf_counter()
    extra = {"actor_incarnation": incarnation}
    try:
        while True:
            loop.maybe_eval()
            if bar is not None and time.perf_counter() - last_report >= 0.5:
                last_report = time.perf_counter()
                lr = loop.learner
                bar.update(
                    {
                        "env_steps": lr.env_steps,
                        "actors_alive": 1,
                        "test_return": loop.last_eval.get("test_return_mean"),
                        "policy_lag": 0,
                    }
                )  # (one process: acts on the latest weights)
            if loop.done() or (max_wall_s is not None and time.perf_counter() - t0 > max_wall_s):
                break
            for rec in actor.step():
                channel.put_episode(episode_bytes(rec, cfg.run.id, sender))
            for data in channel.drain():
                loop.ingest.accept(data)
            loop.train()
            if channel.weights is not None:
                apply_weights(actor, decode_weights(channel.weights, cfg.run.id, expected))
                channel.weights = None
            loop.maybe_checkpoint(extra)
    finally:
        # Ctrl-C or an error: still leave a loadable checkpoint and the curve so far.
        loop.close(extra)
        from launch.processes import close_line

        close_line(bar, cfg)
    return loop.last_eval


def greedy_first_actions(checkpoint, seed: int = 0) -> tuple[int, ...]:
    """The greedy joint action (epsilon 0, evaluation graph) of a checkpoint's networks at
    the first step of one env of its config, seeded ``seed`` (e.g. the one-step games)."""
    import torch

    from ddfg.algos import build
    from learner import checkpoint as ckpt

    state = ckpt.load(checkpoint)
    cfg = C.from_dict(state["config"])
    algo = build(cfg, env_spec(cfg))
    algo.load_state_dict(state["learner"]["algo"])
    env = make_batch_env(cfg.env, 1, seed)
    obs, st, avail = env.reset()
    pol = algo.make_policy()
    out = pol.act(
        obs,
        st,
        avail,
        env.alive(),
        torch.full((1, env.n_agents), -1),
        pol.initial_state(1),
        greedy_graph=True,
    )
    return tuple(int(a) for a in out.actions[0].tolist())
