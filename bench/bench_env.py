"""Env stepping speed: the numba batch env vs the PettingZoo env, one env at a time.

Only env work is timed (step, plus the resets a finished env needs); actions are drawn
from the masks beforehand or between timed calls. One core: the kernels are not parallel.

    python -m bench.bench_env
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # before numba is imported, when run alone

import time  # noqa: E402

import numpy as np  # noqa: E402

from bench.common import print_report  # noqa: E402
from ddfg.envs import BatchHOPredatorPrey, HOPredatorPrey  # noqa: E402

BATCH_SIZES = (16, 64, 256)
TARGET_STEPS_PER_S = 20_000  # at 64 envs
TARGET_RATIO = 100.0
TARGETS = {  # read by bench.run_all
    "env/batch64_steps_per_s": (">=", TARGET_STEPS_PER_S),
    "env/batch64_vs_pettingzoo": (">=", TARGET_RATIO),
}


def random_actions(rng: np.random.Generator, avail: np.ndarray) -> np.ndarray:
    """Uniform over available actions: avail uint8 [..., 6] -> int64 [...]."""
    return (rng.random(avail.shape) * avail).argmax(-1)


def batch_steps_per_s(n_envs: int, seconds: float = 2.0, seed: int = 0) -> float:
    """Env steps/s of BatchHOPredatorPrey at n_envs, timing step() and reset() only."""
    env = BatchHOPredatorPrey(n_envs, seeds=seed)
    return timed_steps_per_s(env, n_envs, seconds, np.random.default_rng(seed))


def timed_steps_per_s(env, n_envs: int, seconds: float, rng: np.random.Generator) -> float:
    """Env steps/s of a batch env under uniform random actions, timing step() and the
    resets of finished envs only (the action draw is untimed)."""
    _, _, avail = env.reset()
    env_steps, timed = 0, 0.0
    while timed < seconds:
        actions = random_actions(rng, avail)  # untimed
        t0 = time.perf_counter()
        _, _, avail, _, term, trunc = env.step(actions)
        done = term | trunc
        if done.any():
            _, _, avail = env.reset(done)
        timed += time.perf_counter() - t0
        env_steps += n_envs
    return env_steps / timed


def single_steps_per_s(seconds: float = 2.0, seed: int = 0) -> float:
    """Steps/s of one HOPredatorPrey through the dict API, timing step() and reset() only."""
    env = HOPredatorPrey()
    rng = np.random.default_rng(seed)
    _, infos = env.reset(seed=seed)
    steps, timed = 0, 0.0
    while timed < seconds:
        actions = {a: int(random_actions(rng, infos[a]["action_mask"])) for a in env.agents}
        t0 = time.perf_counter()
        _, _, _, _, infos = env.step(actions)
        if not env.agents:
            _, infos = env.reset()
        timed += time.perf_counter() - t0
        steps += 1
    return steps / timed


def run(report) -> None:
    """Record figures with report(name, value, unit, note="")."""
    t0 = time.perf_counter()
    BatchHOPredatorPrey(2, seeds=0).reset()  # import and jit (or load the numba cache)
    warm = BatchHOPredatorPrey(8, seeds=0)
    _, _, avail = warm.reset()
    for _ in range(50):
        _, _, avail, _, term, trunc = warm.step(random_actions(np.random.default_rng(0), avail))
        if (term | trunc).any():
            _, _, avail = warm.reset(term | trunc)
    report("env/batch_warmup_s", time.perf_counter() - t0, "s", "jit compile or cache load")

    single = single_steps_per_s()
    report(
        "env/pettingzoo_steps_per_s",
        single,
        "steps/s",
        "HOPredatorPrey, one env, dict API, default settings",
    )
    rates = {}
    for n_envs in BATCH_SIZES:
        rates[n_envs] = batch_steps_per_s(n_envs)
        report(
            f"env/batch{n_envs}_steps_per_s",
            rates[n_envs],
            "env steps/s",
            f"BatchHOPredatorPrey, {n_envs} envs, one core",
        )
    ratio = rates[64] / single
    report(
        "env/batch64_vs_pettingzoo",
        ratio,
        "x",
        f"targets: >= {TARGET_STEPS_PER_S} env steps/s and >= {TARGET_RATIO:.0f}x",
    )


def main() -> None:
    run(print_report())


if __name__ == "__main__":
    main()
