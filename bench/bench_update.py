"""Learner step times: ``DDFG.update`` on 8 episodes x 200 steps, ``graph_update`` and a whole
``Learner.train_round``, with 1 and 2 torch threads.

Each thread count runs in a fresh child process (``torch.set_num_threads`` before any torch
work; OMP/MKL thread variables set to match). The batch is real: a ``Learner`` (default
config: HO-PP, N=9, A=6, M=25, Dmax=3) gets 16 episodes from an ``ActorWorker`` with the
learner's fresh policy (epsilon 1.0: prey are rarely all caught, so episodes run 200 steps),
then ``q_replay.sample(8)``. Besides the medians, the update is re-traced stage by stage with
the same calls ``DDFG.update`` makes, and profiled with torch.profiler at one thread (top
ops by self CPU time and the costliest autograd nodes of the backward pass).

    python -m bench.bench_update            # both thread counts
    python -m bench.bench_update --threads 2   # one thread count
"""

from __future__ import annotations

import argparse
import os
import time

from bench.common import (
    JsonReport,
    LoadMeter,
    budget,
    med,
    relay,
    report_stages,
    report_top_ops,
    run_child,
    spread,
)

THREADS = (1, 2)
TARGET_UPDATE_MS = 400.0
TARGETS = {"update/2t/update_ms": ("<=", TARGET_UPDATE_MS)}
UPDATE_REPS = 9
STAGED_REPS = 5
GRAPH_REPS = 5
ROUND_REPS = 3
QUIET_CORES = 0.3  # a rep counts as quiet below this much CPU used by other processes
LOOP_BUDGET_S = 12.0  # per timing loop: fewer reps when the machine is slow
PROFILE_UPDATES = 2
PROFILE_TOP_OPS = 10
PROFILE_TOP_NODES = 6
BATCH_EPISODES = 8

UPDATE_STAGES = [
    ("rnn_forward", "AgentRNN.forward (online): inputs, fc, GRU over 201 steps, LayerNorm"),
    ("group_factors", "factors.group -> group_factors on the stored adjacency"),
    ("factor_heads", "build_factors (online): gather_hidden + CP heads (with grad)"),
    ("q_taken", "Factors.value_at(taken actions): Q_tot of the batch"),
    ("dense_tables", "Factors.graph on the bootstrapped rows: dense CP tables, scaling, merge"),
    ("max_plus", "max_plus (numba kernel, serial) on the 8 x 200 graphs a target reads"),
    ("target_rnn", "target AgentRNN.forward (no grad)"),
    ("target_heads", "target build_factors + value_at(u*) (no grad)"),
    ("target_v", "factor_v with the target V heads (no grad)"),
    ("backward_q", "loss_q.backward(): GRU BPTT, heads, gathers"),
    ("adam_q", "clip_grad_norm_ + Adam step (Q params)"),
    ("v_step", "factor_v (online) + loss_v backward + Adam step (V heads)"),
]


def run(report, threads=THREADS) -> None:
    for i, t in enumerate(threads):
        env = {"OMP_NUM_THREADS": str(t), "MKL_NUM_THREADS": str(t)}
        args = ["--threads", str(t)]
        args += ["--setup-figures"] if i == 0 else []
        args += ["--profile"] if i == 0 else []  # one thread: the cleanest op split
        relay(run_child("bench.bench_update", args, env=env, timeout=400), report)


# --- the child -------------------------------------------------------------------------------


def _setup():
    from bench.common import default_setup, generate_episodes, make_worker
    from learner.learner import Learner

    cfg, spec = default_setup()
    learner = Learner(cfg, spec)
    worker = make_worker(cfg, learner.algo.make_policy(), 16, seed=0)
    t = time.perf_counter()
    episodes = generate_episodes(worker, 16)
    gen_s = time.perf_counter() - t
    for ep in episodes:
        learner.insert(ep)
    return cfg, spec, learner, episodes, gen_s


def _unpack(batch):
    """The batch as the stage re-traces read it: obs, actions, B, T+1, N, G, adj, avail."""
    obs, actions = batch.obs, batch.actions
    B, T1, N = obs.shape[:3]
    G = B * T1
    return (
        obs,
        actions,
        B,
        T1,
        N,
        G,
        batch.adjacency.reshape(G, N, -1),
        batch.avail.reshape(G, N, -1),
    )


def staged_update(algo, batch) -> dict[str, float]:
    """``DDFG.update`` re-traced with the same calls, timing each stage (ms).

    It trains like ``update`` does (both optimizer steps), so it may alternate with it.
    """
    import torch
    from torch import nn

    from ddfg import schedule
    from ddfg.algos.ops import bootstrap_steps, masked_mean, prev_actions, td_loss
    from ddfg.method.factors import build_factors, factor_v, group
    from ddfg.method.maxplus import max_plus

    a, net = algo.cfg.algo, algo.net
    assert not algo.v_shared, "the stage trace follows update's separate V step"
    marks = [time.perf_counter()]

    def mark():
        marks.append(time.perf_counter())

    obs, actions, B, T1, N, G, adj, avail = _unpack(batch)
    T = T1 - 1
    mask, rewards = batch.mask.float(), batch.rewards.float()
    cont = 1.0 - batch.terminated.float()
    prev = prev_actions(actions)
    h = net.rnn(obs, prev)
    H = h.shape[-1]
    mark()
    groups = group(adj, net.max_order)
    mark()
    f = build_factors(
        net.heads,
        h.reshape(G, N, H),
        adj,
        max_order=net.max_order,
        scaling=net.scaling,
        groups=groups,
    )
    mark()
    taken = torch.cat([actions, torch.zeros(B, 1, N, dtype=torch.long)], 1).reshape(G, N)
    q = f.value_at(taken).reshape(B, T1)[:, :T]
    mark()
    # as update does: max-plus only on the rows a TD target reads
    rows = bootstrap_steps(mask).reshape(-1).nonzero().squeeze(1)
    fg = f.rows(rows).graph(avail[rows])
    mark()
    u_star = torch.zeros(G, N, dtype=torch.long)
    u_star[rows], _ = max_plus(fg, iterations=net.iterations, damping=net.damping)
    mark()
    with torch.no_grad():
        h_t = algo.target.rnn(obs, prev).reshape(G, N, H)
        mark()
        ft = build_factors(
            algo.target.heads, h_t, adj, max_order=net.max_order, scaling=net.scaling, groups=groups
        )
        q_next = ft.value_at(u_star).reshape(B, T1)[:, 1:]
        y = rewards + a.gamma * cont * q_next
        mark()
        v_next, _ = factor_v(algo.target_v, h_t, groups, f.n_factors, f.scale)
        y_v = rewards + a.gamma * cont * v_next.reshape(B, T1)[:, 1:]
        mark()
    over_weight = schedule.learner_values(a, 0)["td_over_weight"]
    loss_q = td_loss(q, y, mask, over_weight)
    algo.q_opt.zero_grad(set_to_none=True)
    loss_q.backward()
    mark()
    nn.utils.clip_grad_norm_(algo._q_params, a.grad_clip_q)
    algo.q_opt.step()
    mark()
    v, _ = factor_v(algo.vheads, h.detach().reshape(G, N, H), groups, f.n_factors, f.scale)
    loss_v = masked_mean((v.reshape(B, T1)[:, :T] - y_v).pow(2), mask)
    algo.v_opt.zero_grad(set_to_none=True)
    loss_v.backward()
    algo.v_opt.step()
    loss_q.item(), loss_v.item()
    mark()
    return {name: (b - a_) * 1e3 for (name, _), a_, b in zip(UPDATE_STAGES, marks, marks[1:])}


def graph_prep(algo, batch) -> None:
    """The no-grad part of ``DDFG.graph_update`` (hidden states, Q_j at max-plus actions,
    V_j, GAE), re-traced with the same calls; the rest is the PPO epochs."""
    import torch

    from ddfg.algos.ops import gae, masked_mean, prev_actions
    from ddfg.method.factors import build_factors, factor_v, group

    a, net = algo.cfg.algo, algo.net
    obs, actions, B, T1, N, G, adj, avail = _unpack(batch)
    T, M = T1 - 1, adj.shape[-1]
    mask = batch.mask.float()
    with torch.no_grad():
        h = net.rnn(obs, prev_actions(actions)).reshape(G, N, -1)
        groups = group(adj, net.max_order)
        f = build_factors(
            net.heads, h, adj, max_order=net.max_order, scaling=net.scaling, groups=groups
        )
        q_j = f.per_factor_at(net.greedy(f, avail))
        _, v_j = factor_v(algo.vheads, h, groups, M, f.scale)
        delta = (q_j - v_j).reshape(B, T1, M)[:, :T]
        adv = gae(delta, mask, a.gamma * a.gae_lambda)
        valid = mask.unsqueeze(-1).expand_as(adv)
        masked_mean(adv, valid)


def _profile(algo, batch, report, prefix: str) -> None:
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(PROFILE_UPDATES):
            algo.update(batch)
    events = list(prof.key_averages())
    self_total = report_top_ops(
        report, f"{prefix}/profile/op", events, PROFILE_UPDATES, PROFILE_TOP_OPS, "update"
    )
    tag = "autograd::engine::evaluate_function: "
    nodes = sorted(
        (e for e in events if e.key.startswith(tag)), key=lambda e: e.cpu_time_total, reverse=True
    )
    bw_total = sum(e.cpu_time_total for e in nodes)
    report(
        f"{prefix}/profile/backward_total",
        bw_total / 1e3 / PROFILE_UPDATES,
        "ms/update",
        "all autograd nodes (both backward passes), CPU time incl. children",
    )
    for e in nodes[:PROFILE_TOP_NODES]:
        name = e.key[len(tag) :]
        report(
            f"{prefix}/profile/backward/{name}",
            e.cpu_time_total / 1e3 / PROFILE_UPDATES,
            "ms/update",
            f"{100 * e.cpu_time_total / max(bw_total, 1):.0f}% of backward; "
            f"{e.count / PROFILE_UPDATES:.0f} nodes/update",
        )
    report(
        f"{prefix}/profile/torch_ops_total",
        self_total / 1e3 / PROFILE_UPDATES,
        "ms/update",
        "self CPU of all torch ops under the profiler (the numba max-plus "
        "kernel is not a torch op)",
    )


def child(threads: int, out: str, *, setup_figures: bool, profile: bool) -> None:
    import torch

    torch.set_num_threads(threads)  # before any torch work in this process
    report = JsonReport(out)
    p = f"update/{threads}t"
    cfg, spec, learner, episodes, gen_s = _setup()
    algo, replay = learner.algo, learner.q_replay
    lengths = sorted(ep.env_steps for ep in episodes)
    full = sum(n == spec.episode_limit for n in lengths)
    if setup_figures:
        report(
            "update/actor_16_episodes_s",
            gen_s,
            "s",
            f"ActorWorker, 16 envs, fresh policy, epsilon 1.0: {full}/16 episodes ran "
            f"{spec.episode_limit} steps (min {lengths[0]})",
        )
        times = []
        for _ in range(20):
            t = time.perf_counter()
            replay.sample(BATCH_EPISODES)
            times.append((time.perf_counter() - t) * 1e3)
        report(
            "update/replay_sample8_ms",
            med(times),
            "ms",
            f"EpisodeReplay.sample(8) from 16 stored: gather, unpackbits, tensors; {spread(times)}",
        )

    batches = [replay.sample(BATCH_EPISODES) for _ in range(4)]
    T = batches[0].actions.shape[1]
    shape = f"{BATCH_EPISODES} episodes x {T} steps, {threads} torch thread(s)"
    t = time.perf_counter()
    algo.update(batches[0])
    report(
        f"{p}/update_first_ms",
        (time.perf_counter() - t) * 1e3,
        "ms",
        "first call: numba kernel load, allocator warm-up",
    )
    algo.update(batches[1])
    times, staged, quiet = [], [], []
    with LoadMeter() as load:
        for i in budget(max(UPDATE_REPS, STAGED_REPS), LOOP_BUDGET_S):
            b = batches[i % len(batches)]
            if i < UPDATE_REPS:
                with LoadMeter() as rep_load:
                    t = time.perf_counter()
                    algo.update(b)
                    times.append((time.perf_counter() - t) * 1e3)
                if rep_load.other_cores < QUIET_CORES:
                    quiet.append(times[-1])
            if i < STAGED_REPS:
                staged.append(staged_update(algo, b))
    report(
        f"{p}/update_ms",
        med(times),
        "ms",
        f"DDFG.update, {shape}; {spread(times, 0)}; {load.note()}",
    )
    if len(quiet) >= 3:
        report(
            f"{p}/update_quiet_ms",
            med(quiet),
            "ms",
            f"the reps during which other processes used < {QUIET_CORES} cores; {spread(quiet, 0)}",
        )
    report_stages(
        report,
        p,
        UPDATE_STAGES,
        staged,
        f"update re-traced stage by stage, alternating with update (median of {len(staged)})",
    )

    if profile:
        _profile(algo, batches[0], report, p)

    gbatch = learner.graph_buffer.latest()
    times = []
    prep = []
    with LoadMeter() as load:
        for _ in budget(GRAPH_REPS + 1, LOOP_BUDGET_S, min_reps=4):
            t = time.perf_counter()
            algo.graph_update(gbatch)
            times.append((time.perf_counter() - t) * 1e3)
            t = time.perf_counter()
            graph_prep(algo, gbatch)
            prep.append((time.perf_counter() - t) * 1e3)
    times, prep = times[1:], prep[1:]
    epochs = cfg.algo.ppo_epochs
    report(
        f"{p}/graph_update_ms",
        med(times),
        "ms",
        f"DDFG.graph_update, {epochs} PPO epochs on the 8 latest episodes; "
        f"{spread(times, 0)}; {load.note()}",
    )
    report(
        f"{p}/graph_update_prep_ms",
        med(prep),
        "ms",
        "its no-grad part: RNN, factors, max-plus, per-factor Q_j/V_j, GAE (re-traced)",
    )
    report(
        f"{p}/graph_update_epoch_ms",
        (med(times) - med(prep)) / epochs,
        "ms",
        "one PPO epoch: graph_probs (hypernetwork), set_log_prob, entropy, backward, Adam",
    )

    rp = cfg.replay
    times = []
    with LoadMeter() as load:
        for _ in budget(ROUND_REPS, LOOP_BUDGET_S, min_reps=2):
            learner.pending = rp.update_every_episodes
            t = time.perf_counter()
            learner.train_round()
            times.append((time.perf_counter() - t) * 1e3)
    report(
        f"{p}/train_round_ms",
        med(times),
        "ms",
        f"Learner.train_round: {rp.updates_per_round} x (sample(8) + update) + "
        f"graph_update; {spread(times, 0)}; {load.note()}",
    )
    report.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--out", default=None, help="child mode: append JSON records here")
    ap.add_argument("--setup-figures", action="store_true", help="child: episode/sample times")
    ap.add_argument("--profile", action="store_true", help="child: torch.profiler figures")
    args = ap.parse_args()
    if args.out:
        child(
            args.threads or int(os.environ.get("OMP_NUM_THREADS", "1")),
            args.out,
            setup_figures=args.setup_figures,
            profile=args.profile,
        )
        return

    def report(name, value, unit, note=""):
        print(f"{name:52s} {value:10.1f} {unit:10s} {note}")

    run(report, (args.threads,) if args.threads else THREADS)


if __name__ == "__main__":
    main()
