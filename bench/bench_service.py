"""End-to-end service figures: ``run.mode=processes`` (one learner and K actor processes over
Zenoh on loopback) on the default config: HO-PP, the paper's update-to-data ratio.

Per actor count K (each in a fresh child process running a real ``ProcessLauncher``):
- env steps/s *trained on*: the learner's ``ddfg_env_steps_total`` over a 120 s window after
  a warm-up (the learner holds the paper's ratio, so this is also what it can digest), with
  the rates of its 40 s sub-windows as the spread: the count moves by a round's 800 steps,
  so a short window reads ~10% either way;
- policy lag: the median of the learner's ``ddfg_policy_lag`` histogram over the window
  (versions between the weights an episode was acted with and the learner's at arrival);
- weight broadcast latency: the learner and the actors run instrumented entry points (the
  same ``LearnerService`` / ``ActorService``, subclassed to note ``time.monotonic()``, which
  is one clock for every process on Linux) from the learner's ``put`` of a version to each
  actor's ``apply_weights`` of it, between env steps, as training runs; beside it the Zenoh
  delivery alone (put -> the actor's subscriber callback) and the actors' episode puts.

``--soak S`` instead runs 4 actors for S seconds and samples the learner's RSS, its ingest
queue and its pending episodes every 30 s.

    python -m bench.bench_service                 # K = 1, 2, 4
    python -m bench.bench_service --actors 4      # one K
    python -m bench.bench_service --soak 1800     # the 30-minute soak
    python -m bench.bench_service --actors 4 KEY=VALUE ...   # a setting side by side
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import tempfile
import threading
import time
from pathlib import Path

from bench.common import LEARNED, JsonReport, LoadMeter, relay, run_child

ACTORS = (1, 2, 4)
WARMUP_S = 45.0  # numba compilation, the first rounds, epsilon still 1
WINDOW_S = 120.0
SUB_WINDOW_S = 40.0  # the window's rate is also reported per sub-window, for its spread
SOAK_SAMPLE_S = 30.0
RECORD_ENV = "DDFG_BENCH_RECORD_DIR"
TARGETS = {
    **{f"service/{k}a/env_steps_per_s": (">=", 500.0) for k in ACTORS},
    "service/4a/broadcast_p99_ms": ("<=", 20.0),
    "service/4a/policy_lag_median": ("<=", 2.0),
}


def run(report, actors=ACTORS) -> None:
    for k in actors:
        relay(
            run_child(
                "bench.bench_service", ["--actors", str(k)], timeout=WARMUP_S + WINDOW_S + 240
            ),
            report,
        )


# --- instrumented children (module level: spawn imports them by name) ----------------------


def _record(name: str, rows: list) -> None:
    d = os.environ.get(RECORD_ENV)
    if d:
        Path(d, name).write_text(json.dumps(rows))


def timed_learner_main(cfg_dict: dict, resume: bool, progress=None) -> None:
    """``run_learner`` with a ``LearnerService`` that notes when each version is put and
    (every ``SOAK_SAMPLE_S``) its RSS, ingest queue length and pending episodes."""
    import torch

    from ddfg import config as C
    from launch.lifecycle import check_ports, stop_on_signals
    from launch.processes import _quiet_logging
    from learner.service import LearnerService, learner_transport

    class TimedLearner(LearnerService):
        puts: list = []
        samples: list = []

        def _publish(self, data: bytes) -> None:
            self.puts.append((self.loop.learner.version, time.monotonic()))
            super()._publish(data)

    _quiet_logging()
    cfg = C.from_dict(cfg_dict)
    torch.set_num_threads(cfg.run.torch_threads)
    stop = stop_on_signals()
    check_ports(cfg)
    with learner_transport(cfg) as transport:
        svc = TimedLearner(cfg, resume=resume, transport=transport, stop=stop, progress=progress)

        def sample() -> None:
            t0 = time.monotonic()
            while not stop.wait(SOAK_SAMPLE_S if svc.samples else 1.0):
                svc.samples.append(
                    {
                        "t": time.monotonic() - t0,
                        "rss_mb": _rss_mb(),
                        "queue": svc.queue.qsize(),
                        "pending": svc.loop.learner.pending,
                        "env_steps": svc.loop.learner.env_steps,
                    }
                )

        threading.Thread(target=sample, daemon=True).start()
        try:
            svc.serve()
        finally:
            _record("learner.json", {"puts": svc.puts, "samples": svc.samples})


def timed_actor_main(cfg_dict: dict, actor_id: int, incarnation: int) -> None:
    """``run_actor`` with an ``ActorService`` that notes when it applies each version."""
    import torch

    from actors.service import ActorService, actor_transport
    from ddfg import config as C
    from launch.lifecycle import stop_on_signals
    from launch.processes import _quiet_logging

    class TimedActor(ActorService):
        applied: list = []
        arrived = float("nan")

        def _on_weights(self, key: str, data: bytes) -> None:
            self.arrived = time.monotonic()
            super()._on_weights(key, data)

        def _apply(self, data: bytes, *, fresh_learner: bool = False) -> bool:
            ok = super()._apply(data, fresh_learner=fresh_learner)
            if ok:
                self.applied.append((self.worker.weights_version, time.monotonic(), self.arrived))
            return ok

    _quiet_logging()
    cfg = C.from_dict(cfg_dict)
    cfg.run.progress = False
    torch.set_num_threads(1)
    stop = stop_on_signals()
    with actor_transport(cfg) as transport:
        svc = TimedActor(cfg, actor_id, incarnation, transport, stop=stop)
        put, puts = transport.put, []

        def timed_put(key, data, block=False):
            t = time.monotonic()
            put(key, data, block=block)
            if "/episodes/" in key:
                puts.append(time.monotonic() - t)

        transport.put = timed_put
        try:
            svc.serve()
        finally:
            _record(f"actor-{actor_id}-{incarnation}.json", svc.applied)
            _record(f"actor-{actor_id}-{incarnation}-puts.json", puts)


def _rss_mb() -> float:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


# --- the child that drives one configuration -------------------------------------------------


def _proc_cpu_s(pid: int | None) -> float:
    """utime + stime of a live process in seconds (0 when gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, TypeError):
        return 0.0


def _service_cpu_s(launcher) -> float:
    procs = [launcher.learner, *launcher.actors.values()]
    return sum(_proc_cpu_s(p.pid) for p in procs if p is not None)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _scrape(port: int) -> dict[str, float]:
    import urllib.request

    from prometheus_client.parser import text_string_to_metric_families

    with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5) as r:
        text = r.read().decode()
    out = {}
    for fam in text_string_to_metric_families(text):
        for s in fam.samples:
            labels = ",".join(f"{k}={v}" for k, v in sorted(s.labels.items()))
            out[f"{s.name}{{{labels}}}" if labels else s.name] = s.value
    return out


def histogram_median(m0: dict, m1: dict, name: str) -> float:
    """Median of a Prometheus histogram's observations between two scrapes (bucket bound)."""
    buckets = sorted(
        (float(k.split("le=")[1].rstrip("}")), m1[k] - m0.get(k, 0.0))
        for k in m1
        if k.startswith(f"{name}_bucket{{")
    )
    total = buckets[-1][1] if buckets else 0.0
    for le, n in buckets:
        if total > 0 and n >= total / 2:
            return le
    return float("nan")


def percentile(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    if not xs:
        return float("nan")
    i = min(len(xs) - 1, max(0, int(round(q / 100 * (len(xs) - 1)))))
    return xs[i]


def drive(
    k: int,
    report,
    *,
    warmup_s: float,
    window_s: float,
    soak_s: float = 0.0,
    run_dir: str | None = None,
    overrides: tuple[str, ...] = (),
) -> None:
    """``run_dir``: train there instead of a temp dir (a new run with the default budget,
    or ``--resume`` of the one there), so a soak is also the start of a real run.
    ``overrides``: extra ``key=value`` settings, for side-by-side trials of a setting."""
    from ddfg import config as C
    from launch.local import prepare_run
    from launch.processes import ProcessLauncher

    tmp = Path(tempfile.mkdtemp(prefix="ddfg-bench-service-"))
    rec_dir = tmp / "records"
    rec_dir.mkdir()
    os.environ[RECORD_ENV] = str(rec_dir)  # spawned children inherit it
    mport = _free_port()
    launch = [
        "run.mode=processes",
        f"run.num_actors={k}",
        f"transport.listen=tcp/127.0.0.1:{_free_port()}",
        f"metrics.port={mport}",
        "run.progress=false",
        *overrides,
    ]
    resume = bool(run_dir) and (Path(run_dir) / "config.yaml").exists()
    if resume:
        base = C.Config()
        base.run.dir = run_dir
        cfg = prepare_run(base, resume=True, overrides=launch)
    elif run_dir:
        cfg = prepare_run(
            C.load_config(
                None, [*LEARNED, *launch, f"run.dir={run_dir}", f"run.id={Path(run_dir).name}"]
            ),
            resume=False,
        )
    else:
        cfg = prepare_run(
            C.load_config(
                None,
                [
                    *LEARNED,
                    *launch,
                    f"run.dir={tmp / 'run'}",
                    f"run.id=bench-{k}a",
                    "run.total_env_steps=1000000000",
                    "checkpoint.every_s=1000000",
                ],
            ),
            resume=False,
        )
    launcher = ProcessLauncher(
        cfg, resume=resume, learner_target=timed_learner_main, actor_target=timed_actor_main
    )
    tag = f"service/{k}a" if not soak_s else "soak/4a"
    launcher.start()
    try:
        t_end = time.monotonic() + warmup_s
        while time.monotonic() < t_end:
            launcher.supervise_once()
            time.sleep(0.5)
        m0, t0, cpu0 = _scrape(mport), time.monotonic(), _service_cpu_s(launcher)
        total = soak_s or window_s
        n_sub = max(1, round(total / SUB_WINDOW_S))
        marks = [(t0, m0["ddfg_env_steps_total"])]  # (time, env steps) per sub-window end
        with LoadMeter() as load:
            for i in range(1, n_sub + 1):
                t_end = t0 + total * i / n_sub
                while time.monotonic() < t_end:
                    launcher.supervise_once()
                    time.sleep(0.5)
                m1, t1 = _scrape(mport), time.monotonic()
                marks.append((t1, m1["ddfg_env_steps_total"]))
            cpu1 = _service_cpu_s(launcher)
    finally:
        launcher.stop()
    wall = t1 - t0
    steps = m1["ddfg_env_steps_total"] - m0["ddfg_env_steps_total"]
    updates = m1["ddfg_learner_updates_total"] - m0["ddfg_learner_updates_total"]
    own = (cpu1 - cpu0) / wall
    subs = [(b[1] - a[1]) / (b[0] - a[0]) for a, b in zip(marks, marks[1:])]
    note = (
        f"{k} actors x {cfg.run.envs_per_actor} envs, {wall:.0f} s window after "
        f"{warmup_s:.0f} s warm-up; {updates:.0f} gradient steps; the learner's own "
        f"metric; {len(subs)} sub-windows of {wall / len(subs):.0f} s: "
        f"{min(subs):.0f} .. {max(subs):.0f}; the service used {own:.1f} cores, other "
        f"processes {max(0.0, load.other_cores - own):.1f}"
    )
    report(f"{tag}/env_steps_per_s", steps / wall, "env steps/s", note)
    report(
        f"{tag}/policy_lag_median",
        histogram_median(m0, m1, "ddfg_policy_lag"),
        "versions",
        "median of ddfg_policy_lag over the window (bucket bound)",
    )
    learner = json.loads((rec_dir / "learner.json").read_text())
    puts = {int(v): t for v, t in learner["puts"]}
    lat, arrive = [], []
    put_ms = []
    for f in rec_dir.glob("actor-*-puts.json"):
        put_ms += [x * 1e3 for x in json.loads(f.read_text())]
    if put_ms:
        note = f"{len(put_ms)} episode puts (congestion control BLOCK) on the actors"
        report(f"{tag}/episode_put_p50_ms", percentile(put_ms, 50), "ms", note)
        report(f"{tag}/episode_put_p99_ms", percentile(put_ms, 99), "ms", note)
    for f in rec_dir.glob("actor-*[0-9].json"):
        for v, t, t_in in json.loads(f.read_text()):
            if int(v) in puts and t0 <= puts[int(v)] <= t1:
                lat.append((t - puts[int(v)]) * 1e3)
                if t_in == t_in and t_in >= puts[int(v)]:  # (the pull at start has none)
                    arrive.append((t_in - puts[int(v)]) * 1e3)
    if lat:
        note = (
            f"{len(lat)} (version, actor) pairs in the window: learner put -> actor "
            "applied (between env steps); versions an actor skipped (a newer one arrived "
            "first) are not counted"
        )
        report(f"{tag}/broadcast_p50_ms", percentile(lat, 50), "ms", note)
        report(f"{tag}/broadcast_p99_ms", percentile(lat, 99), "ms", note)
    if arrive:
        note = "learner put -> the actor's subscriber callback (Zenoh delivery alone)"
        report(f"{tag}/delivery_p50_ms", percentile(arrive, 50), "ms", note)
        report(f"{tag}/delivery_p99_ms", percentile(arrive, 99), "ms", note)
    if soak_s:
        s = learner["samples"]
        inside = [x for x in s if x["t"] >= warmup_s] or s
        report(
            "soak/4a/learner_rss_start_mb",
            inside[0]["rss_mb"],
            "MB",
            f"learner RSS {inside[0]['t']:.0f} s after start",
        )
        report(
            "soak/4a/learner_rss_end_mb",
            inside[-1]["rss_mb"],
            "MB",
            f"learner RSS {inside[-1]['t']:.0f} s after start ({len(s)} samples)",
        )
        report(
            "soak/4a/ingest_queue_max",
            max(x["queue"] for x in s),
            "messages",
            "learner ingest queue (bounded at its capacity), max over samples",
        )
        report(
            "soak/4a/pending_max",
            max(x["pending"] for x in s),
            "episodes",
            "episodes waiting for an update round, max over samples",
        )
        (Path(os.environ.get("DDFG_SOAK_OUT", tmp)) / "soak_samples.json").write_text(json.dumps(s))


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--actors", type=int, action="append")
    p.add_argument("--warmup", type=float, default=WARMUP_S)
    p.add_argument("--window", type=float, default=WINDOW_S)
    p.add_argument("--soak", type=float, default=0.0, help="soak seconds with 4 actors")
    p.add_argument("--run-dir", help="soak: train in this run dir (new, or resumed)")
    p.add_argument("--out", help="JSON-lines file (as a bench.run_all child)")
    p.add_argument("overrides", nargs="*", help="key=value settings for the service")
    args = p.parse_args()

    def printer(name, value, unit, note="", **_):
        print(f"{name:40s} {value:12.2f} {unit:12s} {note}", flush=True)

    report = JsonReport(args.out) if args.out else printer
    if args.soak:
        drive(
            4,
            report,
            warmup_s=args.warmup,
            window_s=args.soak,
            soak_s=args.soak,
            run_dir=args.run_dir,
            overrides=tuple(args.overrides),
        )
    else:
        for k in args.actors or ACTORS:
            drive(
                k,
                report,
                warmup_s=args.warmup,
                window_s=args.window,
                overrides=tuple(args.overrides),
            )
    if args.out:
        report.close()


if __name__ == "__main__":
    main()
