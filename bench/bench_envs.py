"""Env stepping speed of the real envs through their batch adapters: pursuit, mpe_spread,
lbf and rware (and smax where the [smax] extra is installed).

Each env is built from its named config (``deploy/configs/envs/<name>.yaml``) as a batch of
8 copies, the actors' view of it. Only env work is timed (``step``, plus the resets that
finished envs need); actions are drawn uniformly from the available ones between timed
calls. The adapters step their copies in a Python loop on one core (SMAX: one jitted vmap,
its compile excluded). Then the same env while training: a short DDFG ``run.mode=local``
run (acting and learning at the paper's update ratio in one process).

    python -m bench.bench_envs
"""

from __future__ import annotations

import importlib.util
import sys
import time

import numpy as np

from bench.bench_env import random_actions, timed_steps_per_s
from bench.common import LEARNED, print_report

N_ENVS = 8
SECONDS = 3.0  # per env
ENVS = {  # env.name -> (module it needs, note)
    "pursuit": ("pygame", "pettingzoo[sisl] pursuit_v5: 8 pursuers, 30 evaders, 16x16"),
    "mpe_spread": ("mpe2", "mpe2 simple_spread_v3: 3 agents, 3 landmarks"),
    "lbf": ("lbforaging", "lbforaging 8x8, 3 players, 2 foods, forced cooperation"),
    "rware": ("rware", "rware tiny, 2 robots"),
    "smax": ("jaxmarl", "SMAX 3s5z vs the heuristic enemy (jitted vmap)"),
}


def env_steps_per_s(
    name: str, n_envs: int = N_ENVS, seconds: float = SECONDS, seed: int = 0
) -> tuple[float, float]:
    """(env steps/s, build + first reset seconds) of ``env.name=name`` at ``n_envs``."""
    from ddfg.config import load_config
    from ddfg.envs.registry import make_batch_env

    cfg = load_config(None, [f"env.name={name}"])
    t0 = time.perf_counter()
    env = make_batch_env(cfg.env, n_envs, seed)
    _, _, avail = env.reset()
    rng = np.random.default_rng(seed)
    env.step(random_actions(rng, avail))  # SMAX compiles its step here
    env.reset()
    build = time.perf_counter() - t0
    return timed_steps_per_s(env, n_envs, seconds, rng), build


TRAIN_STEPS = 3000


def training_steps_per_s(name: str, steps: int = TRAIN_STEPS) -> float:
    """Env steps/s of a DDFG ``run.mode=local`` run on ``env.name=name`` (one process, one
    torch thread: acting, the paper's update ratio, no evaluation), from its metrics.jsonl."""
    import tempfile

    from ddfg.config import load_config
    from ddfg.records import read_jsonl
    from launch.local import train_local

    with tempfile.TemporaryDirectory(prefix="ddfg-bench-envs-") as tmp:
        cfg = load_config(
            None,
            [
                *LEARNED,
                f"env.name={name}",
                "run.mode=local",
                "run.progress=false",
                f"run.total_env_steps={steps}",
                f"run.dir={tmp}/run",
                "eval.every_env_steps=100000000",
                "eval.episodes=1",
                "metrics.port=0",
                "replay.q_episodes=200",
            ],
        )
        train_local(cfg)
        rows = read_jsonl(f"{tmp}/run/metrics.jsonl")
    last = rows[-1]
    return last["env_steps"] / max(last["wall_time"], 1e-9)


def run(report) -> None:
    """Record figures with report(name, value, unit, note="")."""
    for name, (module, note) in ENVS.items():
        if importlib.util.find_spec(module) is None:  # extras [envs] / [smax] not installed
            print(f"bench_envs: {name} skipped, {module} is not installed", file=sys.stderr)
            continue
        rate, build = env_steps_per_s(name)
        report(
            f"envs/{name}_steps_per_s",
            rate,
            "env steps/s",
            f"{note}; {N_ENVS} envs, random available actions",
        )
        report(f"envs/{name}_build_s", build, "s", "build, first reset and step (SMAX: jit)")
        report(
            f"envs/{name}_training_steps_per_s",
            training_steps_per_s(name),
            "env steps/s",
            f"DDFG run.mode=local, {TRAIN_STEPS} env steps (acting + the paper's update "
            "ratio in one process, no evaluation)",
        )


def main() -> None:
    run(print_report())


if __name__ == "__main__":
    main()
