"""Per-algorithm cost on HO-PP beside DDFG's: action selection for 16 envs on one torch
thread (``Policy.act``, epsilon 0) and one learner update on 8 episodes x 200 steps (the
default config: N=9, A=6), plus the graph-policy update where the family has one.

Each algorithm runs in a fresh child process (one torch thread, its own imports and numba
caches). The batch is real: 16 episodes from an ``ActorWorker`` with the algorithm's fresh
policy at epsilon 1 (episodes run the full 200 steps), then ``q_replay.sample(8)``.

    python -m bench.bench_baselines               # every registered algorithm
    python -m bench.bench_baselines --algo qmix   # one (repeatable)
"""

from __future__ import annotations

import argparse
import os

from bench.common import JsonReport, LoadMeter, med, relay, run_child, spread, time_ms

ACT_REPS = 200
UPDATE_REPS = 5


def run(report, algos=None) -> None:
    from ddfg.algos import known

    env = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    for name in algos or known():
        relay(run_child("bench.bench_baselines", ["--algo", name], env=env, timeout=400), report)


def measure(name: str, report) -> None:
    import numpy as np
    import torch

    from bench.common import default_setup, generate_episodes, make_worker
    from ddfg.envs.registry import make_batch_env
    from learner.learner import Learner

    torch.set_num_threads(1)
    cfg, spec = default_setup([f"algo.name={name}"])
    learner = Learner(cfg, spec)
    algo = learner.algo
    policy = algo.make_policy()
    env = make_batch_env(cfg.env, 16, 0)
    obs, state, avail = (np.array(x) for x in env.reset())
    alive = np.array(env.alive(), dtype=bool)
    prev = torch.full((16, spec.n_agents), -1)
    hidden = policy.initial_state(16)

    def act():
        policy.act(obs, state, avail, alive, prev, hidden, epsilon=0.0)

    with LoadMeter() as load:
        act_ms = time_ms(act, ACT_REPS, warmup=5)
    report(
        f"baselines/{name}/act_ms",
        med(act_ms),
        "ms",
        f"16 envs, 1 thread, {spread(act_ms)}; {load.note()}",
    )
    worker = make_worker(cfg, policy, 16, seed=0, epsilon=1.0)
    for ep in generate_episodes(worker, 16):
        learner.insert(ep)
    batch = learner.q_replay.sample(8)
    with LoadMeter() as load:
        upd = time_ms(lambda: algo.update(batch), UPDATE_REPS, warmup=1)
    report(
        f"baselines/{name}/update_ms",
        med(upd),
        "ms",
        f"8 episodes x 200 steps, 1 thread, {spread(upd)}; {load.note()}",
    )
    if learner.graph_buffer is not None and algo.uses_graph_buffer:
        gb = learner.graph_buffer.latest()
        with LoadMeter() as load:
            g = time_ms(lambda: algo.graph_update(gb), 3, warmup=1)
        report(
            f"baselines/{name}/graph_update_ms",
            med(g),
            "ms",
            f"{algo.cfg.algo.ppo_epochs} PPO epochs on the last 8 episodes, "
            f"{spread(g)}; {load.note()}",
        )


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--algo", action="append")
    p.add_argument("--out")
    args = p.parse_args()
    if args.out:  # a child: one algorithm
        report = JsonReport(args.out)
        for name in args.algo:
            measure(name, report)
        report.close()
        return

    def printer(name, value, unit, note="", **_):
        print(f"{name:40s} {value:10.2f} {unit:4s} {note}", flush=True)

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    run(printer, args.algo)


if __name__ == "__main__":
    main()
