"""The learner on the CPU against ``learner.device=cuda``, side by side in one process: the
Q step (``DDFG.update``), the graph-policy update and a whole ``Learner.train_round`` on
the same batch (8 episodes x 201 steps of the default config with the learned graph:
HO-PP, N=9, A=6, M=25, Dmax=3), then the same batch as a bigger one (``--scale``: as many
episodes again per step, the headroom a GPU has). Needs a CUDA device; run by
``scripts/gpu_check.sh`` on a machine that has one. Not in ``make bench`` (no GPU here).

    python -m bench.bench_device [--out FILE.json] [--reps 7] [--threads 16]
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from bench.common import default_setup, generate_episodes, make_worker, med, shape_note


def _timed(fn, device: torch.device, reps: int, warmup: int = 2) -> list[float]:
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    for _ in range(warmup):
        fn()
    sync()
    out = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        sync()
        out.append((time.perf_counter() - t) * 1e3)
    return out


def measure(device: str, episodes: list, batch_episodes: int, reps: int) -> dict[str, float]:
    from learner.learner import Learner

    over = [f"learner.device={device}", f"replay.batch_episodes={batch_episodes}"]
    cfg, spec = default_setup(over)
    lr = Learner(cfg, spec)
    for ep in episodes:
        lr.insert(ep)
    dev = lr.device
    batch = lr.q_replay.sample(batch_episodes).to(dev)
    gbatch = lr.graph_buffer.latest().to(dev)
    few = max(3, reps // 2)
    out = {
        "update_ms": med(_timed(lambda: lr.algo.update(batch), dev, reps)),
        "graph_update_ms": med(_timed(lambda: lr.algo.graph_update(gbatch), dev, few)),
    }

    def round_() -> None:
        lr.pending = cfg.replay.update_every_episodes
        lr.train_round()

    out["train_round_ms"] = med(_timed(round_, dev, few, warmup=1))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="write the figures here as JSON")
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--threads", type=int, default=1, help="CPU torch threads (both sides)")
    ap.add_argument("--scale", type=int, default=4, help="the bigger batch: this x 8 episodes")
    ap.add_argument("--other", default="cuda", help="the device against the CPU (cpu: a dry run)")
    args = ap.parse_args()
    if args.other.startswith("cuda") and not torch.cuda.is_available():
        print("bench_device: torch sees no CUDA device here; nothing to compare")
        return 2
    torch.set_num_threads(args.threads)
    cfg, spec = default_setup()
    from learner.learner import Learner

    policy = Learner(cfg, spec).algo.make_policy()
    episodes = generate_episodes(make_worker(cfg, policy, epsilon=1.0), 8 * args.scale)
    rows = {}
    other = args.other if args.other != "cpu" else "cpu-again"  # (the dry run's second side)
    for n in (8, 8 * args.scale):  # (the graph update reads the latest 8 episodes either way)
        for name, device in (("cpu", "cpu"), (other, args.other)):
            rows[f"{name}/{n}ep"] = measure(device, episodes, n, args.reps)
            print(f"{name:9s} {n:3d} episodes: {rows[f'{name}/{n}ep']}", flush=True)
    ratios = {
        f"{k}/{n}ep": rows[f"cpu/{n}ep"][k] / rows[f"{other}/{n}ep"][k]
        for n in (8, 8 * args.scale)
        for k in rows["cpu/8ep"]
    }
    result = {
        "device": torch.cuda.get_device_name(0) if torch.cuda.is_available() else args.other,
        "torch": torch.__version__,
        "cpu_threads": args.threads,
        "shape": shape_note(cfg, spec),
        "ms": rows,
        "cpu_over_other": ratios,
        "date": time.strftime("%Y-%m-%d"),
    }
    print(json.dumps(result, indent=1))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
