"""Memory of a full Q replay: ``EpisodeReplay(5000, spec, 25)`` filled with 200-step HO-PP
episodes, measured in a fresh child process (VmRSS / VmHWM from /proc/self/status).

A few real episodes come from an ``ActorWorker`` (16 envs, fresh policy, epsilon 1.0); they
are inserted over and over until the buffer holds 5,000. Storage is preallocated with
``np.zeros`` (pages are only touched when written), so RSS grows as the buffer fills.

    python -m bench.bench_memory
"""

from __future__ import annotations

import argparse
import time

from bench.common import JsonReport, med, proc_status_kb, relay, rss_mb, run_child, spread

CAPACITY = 5000
TARGET_RSS_MB = 2048.0
TARGETS = {"memory/rss_full_mb": ("<=", TARGET_RSS_MB)}


def run(report) -> None:
    relay(run_child("bench.bench_memory", [], timeout=400), report)


def child(out: str) -> None:
    report = JsonReport(out)
    rss_start = rss_mb()
    import torch

    from bench.common import default_setup, generate_episodes, make_worker
    from ddfg.algos import build
    from learner.replay import EpisodeReplay

    cfg, spec = default_setup()
    algo = build(cfg, spec)
    M = algo.n_factors
    worker = make_worker(cfg, algo.make_policy(), 16, seed=0)
    episodes = [ep for ep in generate_episodes(worker, 16) if ep.env_steps == spec.episode_limit]
    if not episodes:
        raise RuntimeError("no full-length episode: the memory figure would be off")
    del worker
    rss_before = rss_mb()
    replay = EpisodeReplay(CAPACITY, spec, M, reward_normalisation=True)
    rss_alloc = rss_mb()
    t = time.perf_counter()
    for i in range(CAPACITY):
        replay.insert(episodes[i % len(episodes)])
    fill_s = time.perf_counter() - t
    rss_full = rss_mb()
    hwm = proc_status_kb("VmHWM") / 1024.0
    sample = []
    for _ in range(20):
        t0 = time.perf_counter()
        replay.sample(8)
        sample.append((time.perf_counter() - t0) * 1e3)
    shape = f"{CAPACITY} x {spec.episode_limit}-step episodes, N={spec.n_agents}, M={M}"
    report(
        "memory/rss_process_mb",
        rss_before,
        "MB",
        f"VmRSS after imports, policy, 16 real episodes (interpreter alone: {rss_start:.0f} MB)",
    )
    report(
        "memory/rss_allocated_mb",
        rss_alloc,
        "MB",
        "VmRSS right after EpisodeReplay(...): np.zeros pages are not touched yet",
    )
    report(
        "memory/rss_full_mb",
        rss_full,
        "MB",
        f"VmRSS with the buffer full ({shape}); {len(episodes)} distinct episodes "
        "inserted repeatedly",
    )
    report("memory/rss_growth_mb", rss_full - rss_before, "MB", "full minus before the buffer")
    report(
        "memory/replay_nbytes_mb",
        replay.nbytes() / 2**20,
        "MB",
        "EpisodeReplay.nbytes(): obs uint8, state uint8, masks, bit-packed adjacency",
    )
    parts = {k: a.nbytes / 2**20 for k, a in replay.data.items() if a.ndim > 1}
    top = ", ".join(f"{k} {v:.0f}" for k, v in sorted(parts.items(), key=lambda kv: -kv[1]))
    report("memory/replay_obs_mb", parts["obs"], "MB", f"largest arrays (MB): {top}")
    report("memory/rss_peak_mb", hwm, "MB", "VmHWM (peak RSS) of the child")
    report(
        "memory/insert_us",
        fill_s / CAPACITY * 1e6,
        "us/episode",
        "EpisodeReplay.insert of a 200-step episode (copies, packbits, reward moments)",
    )
    report(
        "memory/sample8_full_ms",
        med(sample),
        "ms",
        f"sample(8) from the full buffer; {spread(sample)}",
    )
    # The learner process also trains: one update on a batch from the full buffer shows the
    # peak with the autograd activations on top (8 episodes x 200 steps).
    torch.set_num_threads(1)
    algo.update(replay.sample(8))
    report(
        "memory/rss_after_update_mb",
        rss_mb(),
        "MB",
        "VmRSS after one DDFG.update on sample(8) from the full buffer",
    )
    report(
        "memory/rss_peak_update_mb",
        proc_status_kb("VmHWM") / 1024.0,
        "MB",
        "VmHWM including the update's activations and gradients (learner process estimate)",
    )
    report.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="child mode: append JSON records here")
    args = ap.parse_args()
    if args.out:
        child(args.out)
        return
    run(lambda name, value, unit, note="": print(f"{name:28s} {value:10.1f} {unit:10s} {note}"))


if __name__ == "__main__":
    main()
