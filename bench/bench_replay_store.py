"""The on-disk Q replay (``replay.persist``, ``learner.store``): the learner's update rate
with and without it side by side, what an episode costs on the update path and on disk, and
how long a full buffer takes to reload.

One child process (one torch thread), the default config (HO-PP, N=9, A=6, M=25, Dmax=3,
learned graph policy). 16 real episodes come from an ``ActorWorker`` (fresh policy, epsilon
1.0: 200-step episodes). Two ``Learner``s take the same episodes; one has a ``ReplayStore``
attached (its writer thread beside the updates, as in the service). Their rounds (4 new
episodes, then ``train_round``) alternate, so both see the same machine load. The reload
fills a store with ``--capacity`` episodes (the 16 over and over), closes it and times
``ReplayStore.load`` into a fresh replay (the files are in the page cache: a warm read).

    python -m bench.bench_replay_store                 # 5,000 episodes, 4 rounds each
    python -m bench.bench_replay_store --capacity 1000 --rounds 2
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time

from bench.common import JsonReport, med, relay, run_child, spread

CAPACITY = 5000
ROUNDS = 4
INSERT_REPS = 200


def run(report, capacity: int = CAPACITY, rounds: int = ROUNDS) -> None:
    env = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    args = ["--capacity", str(capacity), "--rounds", str(rounds)]
    relay(run_child("bench.bench_replay_store", args, env=env, timeout=600), report)


def child(out: str, capacity: int, rounds: int) -> None:
    import torch

    torch.set_num_threads(1)
    from actors.sync import episode_bytes
    from bench.common import default_setup, generate_episodes, make_worker, shape_note
    from learner.learner import Learner
    from learner.replay import EpisodeReplay
    from learner.store import ReplayStore

    report = JsonReport(out)
    cfg, spec = default_setup()
    tmp = tempfile.mkdtemp(prefix="bench-replay-store-")
    try:
        plain, stored = Learner(cfg, spec), Learner(cfg, spec)
        store = ReplayStore(f"{tmp}/run", stored.q_replay)
        store.load()
        store.attach()
        worker = make_worker(cfg, plain.algo.make_policy(), 16, seed=0)
        episodes = generate_episodes(worker, 16)
        for ep in episodes:
            plain.insert(ep)
            stored.insert(ep)
        # the update path: rounds alternate between the two learners (one untimed first:
        # numba compiles the kernels)
        times: dict[str, list[float]] = {"plain": [], "store": []}
        k = 0
        for r in range(rounds + 1):
            for name, lr in (("plain", plain), ("store", stored)):
                t = time.perf_counter()
                for j in range(cfg.replay.update_every_episodes):
                    lr.insert(episodes[(k + j) % len(episodes)])
                while lr.ready():
                    lr.train_round()
                if r > 0:
                    times[name].append(time.perf_counter() - t)
            k += cfg.replay.update_every_episodes
        steps = cfg.replay.updates_per_round
        note = f"{shape_note(cfg, spec)}; {steps} updates + graph update per round"
        for name, what in (("plain", "without the store"), ("store", "with the store")):
            report(
                f"replay_store/{name}_updates_per_s",
                steps / med(times[name]),
                "updates/s",
                f"{what}: rounds of 4 inserts + train_round ({spread(times[name])} s/round); "
                f"{note}",
            )
        report(
            "replay_store/update_rate_ratio",
            med(times["plain"]) / med(times["store"]),
            "x",
            "updates/s with the store over without (1.0: no cost)",
        )
        # what an episode costs on the update path: insert alone vs insert + copy + queue
        ins: dict[str, list[float]] = {"plain": [], "store": []}
        for i in range(INSERT_REPS):
            for name, lr in (("plain", plain), ("store", stored)):
                t = time.perf_counter()
                lr.q_replay.insert(episodes[i % len(episodes)])
                ins[name].append((time.perf_counter() - t) * 1e6)
        for name, what in (("plain", "EpisodeReplay.insert"), ("store", "insert + store")):
            report(
                f"replay_store/{name}_insert_us",
                med(ins[name]),
                "us/episode",
                f"{what} (200-step episode); {spread(ins[name])}",
            )
        store.close()
        T = med([float(ep.env_steps) for ep in episodes])
        report(
            "replay_store/bytes_per_episode",
            store.bytes_written / store.written,
            "bytes",
            f"on disk per episode (median T={T:.0f}): record head + the replay's arrays, "
            f"obs/state {spec.obs_dtype}/{spec.state_dtype}, bit-packed adjacency; "
            f"the wire Episode: {len(episode_bytes(episodes[0], 'bench', 'actor-0'))} bytes",
        )
        # the reload of a full buffer
        full = EpisodeReplay(capacity, spec, stored.algo.n_factors, reward_normalisation=True)
        writer = ReplayStore(f"{tmp}/full", full)
        writer.load()
        writer.attach()
        t = time.perf_counter()
        for i in range(capacity):
            full.insert(episodes[i % len(episodes)])
        writer.close()
        write_s = time.perf_counter() - t
        mb = writer.bytes_written / 2**20
        report(
            "replay_store/fill_write_mb_per_s",
            mb / write_s,
            "MB/s",
            f"{capacity} inserts with the writer, until the last is on disk ({mb:,.0f} MB, "
            f"{write_s:.1f} s)",
        )
        back = EpisodeReplay(capacity, spec, stored.algo.n_factors, reward_normalisation=True)
        reader = ReplayStore(f"{tmp}/full", back)
        t = time.perf_counter()
        n = reader.load()
        load_s = time.perf_counter() - t
        assert len(back) == capacity and back.id_range() == full.id_range(), (n, len(back))
        report(
            "replay_store/reload_full_s",
            load_s,
            "s",
            f"ReplayStore.load of {n} episodes ({len(reader.segments)} segments, "
            f"{mb:,.0f} MB, warm page cache) into a fresh {capacity}-episode replay",
        )
        report("replay_store/reload_mb_per_s", mb / load_s, "MB/s", "read + crc32 + copy")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    report.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="child mode: append JSON records here")
    ap.add_argument("--capacity", type=int, default=CAPACITY, help="episodes of the reload")
    ap.add_argument("--rounds", type=int, default=ROUNDS, help="timed rounds per learner")
    args = ap.parse_args()
    if args.out:
        child(args.out, args.capacity, args.rounds)
        return
    run(
        lambda name, value, unit, note="": print(f"{name:36s} {value:12,.2f} {unit:10s} {note}"),
        args.capacity,
        args.rounds,
    )


if __name__ == "__main__":
    main()
