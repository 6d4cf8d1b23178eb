"""SMAX (JaxMARL, extra [smax]) on 3s5z: env steps/s on one core and the end-to-end rate.

The whole child process is pinned to one core (jax's CPU thread pool too). Env figures:
``BatchSMAX`` of 8 and of 32 envs (one jitted vmap of SMAX's step per batch), uniform
random available actions drawn between timed calls, only ``step`` and the resets of finished
envs timed, the compile excluded; beside them the start-up: build + first reset + first step
(jax's compile) of the first batch env in the process (8 envs), then of a 4-env one (what
the learner's evaluation env costs beside the actors' env) and a 32-env one. The persistent
compilation cache is pointed at a fresh temporary directory, so these are cold compiles.
Then the end-to-end rate: a short DDFG ``run.mode=local`` run on 3s5z (acting, the paper's
update ratio), env steps over its ``metrics.jsonl`` wall time (imports not included): in a
fresh process (jax compiles, as a new run does) with 8 envs and evaluations of 8 episodes,
and with the defaults, 16 envs and evaluations of 10 (two batch sizes); and with 8 envs in
this process after its 8-env compile (the steady rate of a long run).

Where the time goes (``--profile``, 3s5z, 8 envs, 2026-12-24): a warm 3,000-step local run
spends about 2/3 of its time in the learner's DDFG update (half of that in max-plus for the
target actions), 1/6 acting, and only a few percent in SMAX itself; a cold short run
spends as much again on jax's compile. Hence BatchSMAX pads every batch to a multiple of 8
envs (the actors' env and the evaluation env share one compile when they round alike),
keeps compiled functions on disk between processes (``DDFG_JAX_CACHE``), and brings each
step's outputs to the host as one array with numpy arguments passed straight in. Measured
against bfd160d (the BatchSMAX before them) in alternating fresh processes on one machine:
the default-config cold run (16 envs, evaluations of 10) 160, 163 -> 231, 240 env steps/s
(x1.46: one compile instead of two); env stepping in the side-by-side section below.

    python -m bench.bench_smax             # the figures
    python -m bench.bench_smax --profile   # plus cProfile's top functions of each part
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
import time

from bench.common import JsonReport, print_report, run_child

MAP = "3s5z"
SECONDS = 4.0  # timed env stepping per batch size
BATCHES = (8, 32)
TRAIN_STEPS = 3000


def one_core() -> str:
    """Pin this process (and the threads it starts later) to one core; says which."""
    try:
        core = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {core})
        return f"pinned to core {core}"
    except (AttributeError, OSError):
        return "not pinned"


def fresh_cache() -> str:
    """A new, empty persistent compilation cache for this process (cold compiles)."""
    path = tempfile.mkdtemp(prefix="ddfg-bench-jax-")
    atexit.register(shutil.rmtree, path, ignore_errors=True)
    os.environ["DDFG_JAX_CACHE"] = path
    return path


def startup_s(n_envs: int, seed: int = 0):
    """(env, seconds to build, reset and step it once: jax's compile where not cached)."""
    import numpy as np

    from ddfg.envs.smax import BatchSMAX

    t0 = time.perf_counter()
    env = BatchSMAX(n_envs, seeds=seed, map_name=MAP, max_steps=100)
    env.reset()
    env.step(np.full((n_envs, env.n_agents), 4))  # everyone stops: always available
    env.reset()
    return env, time.perf_counter() - t0


def steps_per_s(env, seconds: float = SECONDS, seed: int = 0) -> float:
    import numpy as np

    from bench.bench_env import timed_steps_per_s

    return timed_steps_per_s(env, env.n_envs, seconds, np.random.default_rng(seed))


def training_steps_per_s(
    steps: int = TRAIN_STEPS, envs: int = 8, eval_episodes: int = 8
) -> tuple[float, float]:
    """(env steps/s, win rate of the last evaluation) of a short DDFG local-mode run."""
    from ddfg.config import load_config
    from ddfg.records import read_jsonl
    from launch.local import train_local

    with tempfile.TemporaryDirectory(prefix="ddfg-bench-smax-") as tmp:
        cfg = load_config(
            None,
            [
                "env.name=smax",
                f"env.kwargs={{map_name: {MAP}}}",
                "run.mode=local",
                "run.progress=false",
                f"run.envs_per_actor={envs}",
                f"run.total_env_steps={steps}",
                f"run.dir={tmp}/run",
                f"eval.every_env_steps={steps}",
                f"eval.episodes={eval_episodes}",
                "metrics.port=0",
                "logging.tensorboard=false",
            ],
        )
        train_local(cfg)
        rows = read_jsonl(f"{tmp}/run/metrics.jsonl")
    last = rows[-1]
    won = [r["test_battle_won_mean"] for r in rows if "test_battle_won_mean" in r]
    return last["env_steps"] / max(last["wall_time"], 1e-9), won[-1]


def run(report, profile: bool = False) -> None:
    """Record figures with report(name, value, unit, note="")."""
    import importlib.util

    if importlib.util.find_spec("jaxmarl") is None:
        print("bench_smax: skipped, jaxmarl is not installed (extra [smax])", file=sys.stderr)
        return
    pinned = one_core()
    fresh_cache()
    prof = _profiler(profile)
    envs = {}
    for b, which in (
        (8, "the first batch env of the process"),
        (4, "after the 8-env one (as the evaluation env of 4 episodes beside 8-env actors)"),
        (32, "after the 8- and 4-env ones"),
    ):
        with prof(f"start-up of {b} envs"):
            env, s = startup_s(b)
        if b in BATCHES:
            envs[b] = env
        report(f"smax/startup_{b}envs_s", s, "s", f"build + first reset + step, {which}")
    for b, env in envs.items():
        with prof(f"stepping {b} envs"):
            rate = steps_per_s(env)
        report(
            f"smax/steps_per_s_{b}envs",
            rate,
            "env steps/s",
            f"{MAP}, {b} envs, one jitted vmap, random available actions; {pinned}",
        )
    # cold: a fresh process (jax compiles the env as a new run does); warm: this process,
    # whose jit cache holds the 8-env functions (the steady rate of a long run)
    for envs in (8, 16):
        for rec in run_child("bench.bench_smax", ["--train", str(envs)], timeout=900):
            report(rec["name"], rec["value"], rec["unit"], rec["note"] + f"; {pinned}")
    with prof("training"):
        rate, won = training_steps_per_s()
    report(
        "smax/3s5z_training_warm_steps_per_s",
        rate,
        "env steps/s",
        f"the same run in a process that has compiled the 8-env SMAX already (win rate "
        f"{won:.2f}); {pinned}",
    )


def train_child(out: str, envs: int) -> None:
    """A cold training figure, in this fresh process (``--train ENVS --out FILE``): 8 envs
    with evaluations of 8 episodes, or 16 with 10 (the defaults: two batch sizes)."""
    one_core()
    fresh_cache()
    report = JsonReport(out)
    episodes = 8 if envs == 8 else 10
    try:
        rate, won = training_steps_per_s(envs=envs, eval_episodes=episodes)
        name = "" if envs == 8 else f"_{envs}envs_eval{episodes}"
        report(
            f"smax/3s5z_training{name}_steps_per_s",
            rate,
            "env steps/s",
            f"DDFG run.mode=local in a fresh process, {TRAIN_STEPS} env steps, {envs} envs, "
            f"the paper's update ratio, evaluations of {episodes} episodes at 0 and "
            f"{TRAIN_STEPS} (win rate {won:.2f}); jax's compile included, imports not",
        )
    finally:
        report.close()


def _profiler(on: bool):
    """A context manager factory: with ``on``, cProfile's top 25 (cumulative) per block."""
    import contextlib

    @contextlib.contextmanager
    def block(title: str):
        if not on:
            yield
            return
        import cProfile
        import pstats

        pr = cProfile.Profile()
        pr.enable()
        try:
            yield
        finally:
            pr.disable()
            print(f"\n=== profile: {title}", file=sys.stderr)
            pstats.Stats(pr, stream=sys.stderr).sort_stats("cumulative").print_stats(25)

    return block


def main() -> None:
    args = sys.argv[1:]
    if "--train" in args:
        train_child(args[args.index("--out") + 1], int(args[args.index("--train") + 1]))
        return
    run(print_report(width=36), profile="--profile" in sys.argv[1:])


if __name__ == "__main__":
    main()
