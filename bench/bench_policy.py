"""Action selection on the actor: ``DDFGPolicy.act`` for 16 HO-PP envs on one torch thread.

One call = GRU step, graph policy (hypernetwork, softmax), graph sampling, set log-probs,
factor grouping and CP heads, dense tables, max-plus (4 iterations, numba kernel). The
breakdown re-traces ``act`` with the same calls, timing each stage, in passes that
alternate with the real calls, on the same inputs (the default config,
``make_batch_env(cfg.env, 16, 0).reset()``); torch.profiler gives the top ops. Then
``ActorWorker.step`` as a whole (act, epsilon-greedy, recording, env step, episode ends):
actor env steps/s.

    python -m bench.bench_policy
"""

from __future__ import annotations

import time

import numpy as np
import torch

from bench.common import (
    N_ENVS,
    LoadMeter,
    budget,
    default_setup,
    make_worker,
    med,
    print_report,
    report_stages,
    report_top_ops,
    shape_note,
    spread,
    time_ms,
)

TARGET_ACT_MS = 5.0
TARGETS = {"policy/act_ms": ("<=", TARGET_ACT_MS)}
ACT_REPS = 400
WORKER_STEPS = 400  # two full 200-step episodes per env: episode ends are included
PROFILE_CALLS = 100
PROFILE_TOP = 8


def _inputs(cfg, n_envs: int = N_ENVS):
    from ddfg.envs.registry import make_batch_env

    env = make_batch_env(cfg.env, n_envs, 0)
    obs, state, avail = (np.array(x) for x in env.reset())  # copies: the env returns views
    alive = np.array(env.alive(), dtype=bool)
    return obs, state, avail, alive


STAGES = [
    ("rnn_step", "AgentRNN.step: inputs (one-hot, ids), fc, one GRU step, LayerNorm"),
    ("graph_probs", "GraphPolicy.forward: hypernetwork on the state, bmm, softmax"),
    ("graph_sample", "sample_factor_graph: multinomial, Dmax draws per factor"),
    ("set_log_prob", "set_log_prob: exact quasi-multinomial set log-probabilities"),
    ("group_factors", "factors.group -> group_factors: agents per order"),
    ("factor_heads", "build_factors given the groups: gather_hidden + CP heads + scales"),
    ("dense_tables", "Factors.graph: dense CP tables, scaling, merge_duplicates"),
    ("max_plus", "max_plus (auto backend = numba): conversion, kernel, evaluate()"),
    ("epsilon_greedy", "epsilon_greedy (a no-op at epsilon 0)"),
]


@torch.no_grad()
def staged_act(pol, obs, state, avail, alive, prev, hidden, gen, eps: float) -> dict:
    """``DDFGPolicy.act`` (sampled graph) re-traced stage by stage with the same calls;
    returns each stage's wall time in ms for this one pass."""
    from ddfg.algos.base import epsilon_greedy
    from ddfg.method.factors import build_factors, group
    from ddfg.method.graph_policy import sample_factor_graph, set_log_prob
    from ddfg.method.maxplus import max_plus

    clock = time.perf_counter
    out = {}
    t0 = clock()
    h, _ = pol.rnn.step(torch.as_tensor(obs), torch.as_tensor(prev), hidden)
    st, av = torch.as_tensor(state), torch.as_tensor(avail, dtype=torch.bool)
    al = torch.as_tensor(alive, dtype=torch.bool)
    t1 = clock()
    probs = pol.graph_probs(h, st, al)
    t2 = clock()
    adj = sample_factor_graph(probs, pol.max_order, generator=gen)
    t3 = clock()
    set_log_prob(probs, adj, pol.max_order)
    t4 = clock()
    groups = group(adj, pol.max_order)
    t5 = clock()
    f = build_factors(
        pol.heads, h, adj, max_order=pol.max_order, scaling=pol.scaling, groups=groups
    )
    t6 = clock()
    fg = f.graph(av)
    t7 = clock()
    actions, _ = max_plus(fg, iterations=pol.iterations, damping=pol.damping)
    t8 = clock()
    epsilon_greedy(actions, av, eps, gen)
    t9 = clock()
    marks = [t0, t1, t2, t3, t4, t5, t6, t7, t8, t9]
    for (name, _), a, b in zip(STAGES, marks, marks[1:]):
        out[name] = (b - a) * 1e3
    return out


def _profile_act(act, report) -> None:
    """torch.profiler over PROFILE_CALLS calls: the top ops by self CPU time."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(PROFILE_CALLS):
            act()
    events = prof.key_averages()
    total = report_top_ops(report, "policy/profile", events, PROFILE_CALLS, PROFILE_TOP, "act")
    report(
        "policy/profile/torch_ops_total",
        total / 1e3 / PROFILE_CALLS,
        "ms/call",
        "self CPU of all torch ops under the profiler (the numba max-plus kernel is not "
        "a torch op and is not counted; profiler overhead inflates small ops)",
    )


def run(report) -> None:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        _run(report)
    finally:
        torch.set_num_threads(threads)


def _run(report) -> None:
    from ddfg.algos import build

    cfg, spec = default_setup()
    torch.manual_seed(0)
    algo = build(cfg, spec)
    pol = algo.make_policy()
    shape = f"{N_ENVS} envs, {shape_note(cfg, spec)}, 1 torch thread"
    obs, state, avail, alive = _inputs(cfg)
    prev = torch.full((N_ENVS, spec.n_agents), -1, dtype=torch.long)
    hidden = pol.initial_state(N_ENVS)
    gen = torch.Generator().manual_seed(0)

    def act(eps: float = 0.0):
        return pol.act(obs, state, avail, alive, prev, hidden, epsilon=eps, generator=gen)

    time_ms(act, 0, warmup=20)  # loads the numba kernels, warms the caches
    # act and its stage-by-stage re-trace alternate, so both see the same machine load
    times, runs = [], []
    with LoadMeter() as load:
        for _ in budget(ACT_REPS, 8.0, min_reps=100):
            t = time.perf_counter()
            act()
            times.append((time.perf_counter() - t) * 1e3)
            runs.append(staged_act(pol, obs, state, avail, alive, prev, hidden, gen, 0.0))
    report(
        "policy/act_ms",
        med(times),
        "ms",
        f"DDFGPolicy.act, epsilon 0; {shape}; {spread(times)}; {load.note()}",
    )
    eps = cfg.algo.epsilon_finish
    times = time_ms(lambda: act(eps), ACT_REPS // 2, warmup=5)
    report(
        "policy/act_eps_ms",
        med(times),
        "ms",
        f"act at epsilon={eps} (adds epsilon_greedy); {spread(times)}",
    )
    report_stages(
        report,
        "policy",
        STAGES,
        runs,
        f"act re-traced stage by stage, alternating with the act calls (median of "
        f"{len(runs)}; stage medians sum to "
        f"{sum(med([r[n] for r in runs]) for n, _ in STAGES):.2f} ms)",
    )

    _profile_act(act, report)

    worker = make_worker(cfg, algo.make_policy(), N_ENVS, seed=0)
    for _ in range(10):
        worker.step()
    times, ended = [], []
    with LoadMeter() as load:
        for _ in range(WORKER_STEPS):
            t = time.perf_counter()
            finished = worker.step()
            dt = (time.perf_counter() - t) * 1e3
            times.append(dt)
            if finished:
                ended.append(dt)
    total_s = sum(times) / 1e3
    report(
        "policy/worker_step_ms",
        med(times),
        "ms",
        f"ActorWorker.step, {N_ENVS} envs, epsilon schedule start (1.0); {spread(times)}; "
        f"{load.note()}",
    )
    if ended:
        report(
            "policy/worker_step_episode_end_ms",
            med(ended),
            "ms",
            f"steps where episodes ended (extra act on the final obs, copies, reset); "
            f"{len(ended)} such steps",
        )
    report(
        "policy/worker_env_steps_per_s",
        N_ENVS * WORKER_STEPS / total_s,
        "env steps/s",
        f"{N_ENVS} x {WORKER_STEPS} steps / total time, episode ends included",
    )


def main() -> None:
    run(print_report(44, "12.3f"))


if __name__ == "__main__":
    main()
