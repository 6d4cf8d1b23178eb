"""Run directories and local (single-process) mode: the learner and actor services of the
distributed run on an in-process transport, polled in turn on one thread."""

from __future__ import annotations

import time
from pathlib import Path

import torch
import yaml

from ddfg import config as C
from ddfg.envs.registry import make_batch_env
from learner.loop import EVAL_SEED_OFFSET, check_checkpoint_config  # noqa: F401
from protocol.transport import InProcessHub, InProcessTransport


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
    ``prepared``: the caller already ran ``prepare_run`` (the CLI does).

    The learner and one actor are the services of processes mode (``LearnerService``,
    ``ActorService``) on an in-process transport, polled in turn on this thread: between
    two steps of the actor's envs the learner takes every episode, trains as the
    update-to-data ratio allows and publishes its weights, which the actor applies before
    its next step. So a seed fixes the run, and the codec, validation, flow of weights,
    liveliness and status are the ones the distributed service runs."""
    from actors.service import ActorService
    from learner.service import LearnerService

    if not prepared:
        cfg = prepare_run(cfg, resume=resume, config_file=config_file, overrides=overrides)
    torch.set_num_threads(cfg.run.torch_threads)
    from launch.processes import close_line, progress_line

    hub = InProcessHub()  # this run's own: never shared with another run in this process
    bar = None
    with InProcessTransport(hub) as lt, InProcessTransport(hub) as at:
        learner = LearnerService(cfg, resume=resume, transport=lt)
        loop = learner.loop
        incarnation = int(loop.extra_state.get("actor_incarnation", -1)) + 1
        loop.extra_state = {**loop.extra_state, "actor_incarnation": incarnation}
        bar = progress_line(cfg, loop.learner.env_steps, actors=1)
        learner.progress = bar.update if bar is not None else None
        actor = ActorService(cfg, 0, incarnation, at, flow_control=False)
        t0 = time.perf_counter()
        try:
            learner.start()
            actor.start()
            while learner.poll(timeout_s=0, drain=True) and not actor.stop.is_set():
                if max_wall_s is not None and time.perf_counter() - t0 > max_wall_s:
                    break
                actor.poll()
        finally:
            # Ctrl-C or an error: still leave a loadable checkpoint and the curve so far.
            try:
                actor.finish()
            finally:
                learner.finish()
                close_line(bar, cfg)
    return loop.last_eval


def greedy_first_actions(checkpoint, seed: int = 0) -> tuple[int, ...]:
    """The greedy joint action (epsilon 0, evaluation graph) of a checkpoint's networks at
    the first step of one env of its config, seeded ``seed`` (e.g. the one-step games)."""
    import torch

    from learner import checkpoint as ckpt

    _, cfg, algo = ckpt.load_algo(checkpoint)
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
