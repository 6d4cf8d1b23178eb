"""Helpers shared by the bench modules: the default setup, episode generation, timing,
memory readings and child processes that hand their figures back as JSON lines.

Not a bench module itself (``bench.run_all`` lists the modules it runs).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

N_ENVS = 16  # envs per actor in the default config (run.envs_per_actor)


# The benchmarks time DDFG with its learned graph policy (the costlier path, and the one
# every earlier figure measured), whatever the default graph policy is.
LEARNED = ["algo.graph_policy=learned"]


def default_setup(overrides: list[str] | None = None):
    """(cfg, spec) of the default config with the learned graph policy (DDFG; another
    ``algo.name`` in ``overrides``: its defaults): HO-PP, N=9, A=6, M=25, Dmax=3."""
    from ddfg.config import load_config
    from ddfg.envs.registry import env_spec

    overrides = list(overrides or [])
    names = [o.split("=", 1)[1] for o in overrides if o.startswith("algo.name=")]
    # the graph policy is DDFG's key: another algorithm's config refuses it
    learned = LEARNED if names[-1:] in ([], ["ddfg"]) else []
    cfg = load_config(None, [*learned, *overrides])
    return cfg, env_spec(cfg)


def shape_note(cfg, spec) -> str:
    a = cfg.algo
    return (
        f"N={spec.n_agents}, A={spec.n_actions}, M={cfg.algo.factor_count(spec.n_agents)}, "
        f"Dmax={a.max_order}, {a.maxplus_iterations} max-plus it"
    )


def make_worker(cfg, policy, n_envs: int = N_ENVS, seed: int = 0, epsilon=None):
    """An ``ActorWorker`` on ``n_envs`` HO-PP envs; epsilon defaults to the config's schedule
    (1.0 at the start of training: what a fresh actor runs)."""
    from ddfg.envs.registry import make_batch_env
    from ddfg.rollout import ActorWorker, linear_epsilon

    a = cfg.algo
    if epsilon is None:
        epsilon = linear_epsilon(a.epsilon_start, a.epsilon_finish, a.epsilon_anneal_steps)
    return ActorWorker(make_batch_env(cfg.env, n_envs, seed), policy, seed=seed, epsilon=epsilon)


def generate_episodes(worker, n: int, max_steps: int = 100_000) -> list:
    """Step ``worker`` until ``n`` episodes have ended (a fresh policy rarely catches every
    prey, so HO-PP episodes run the full 200 steps)."""
    episodes: list = []
    steps = 0
    while len(episodes) < n:
        episodes += worker.step()
        steps += 1
        if steps > max_steps:
            raise RuntimeError(f"only {len(episodes)} episodes after {steps} steps")
    return episodes


def time_ms(fn: Callable[[], object], reps: int, warmup: int = 1) -> list[float]:
    """Wall times of ``fn()`` in milliseconds, after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t) * 1e3)
    return out


def budget(reps: int, seconds: float, min_reps: int = 3):
    """Yield 0..reps-1, stopping early (after ``min_reps``) once ``seconds`` have passed, so
    a loaded machine cannot stretch a module's runtime without bound."""
    deadline = time.perf_counter() + seconds
    for i in range(reps):
        if i >= min_reps and time.perf_counter() > deadline:
            return
        yield i


def med(xs: list[float]) -> float:
    return statistics.median(xs)


def spread(xs: list[float], digits: int = 2) -> str:
    """ "median of n, min .. max" for a note."""
    return f"median of {len(xs)}, min {min(xs):.{digits}f} .. max {max(xs):.{digits}f}"


def proc_status_kb(key: str) -> int:
    """A ``/proc/self/status`` field in kB (VmRSS, VmHWM, ...); 0 where unavailable."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def rss_mb() -> float:
    return proc_status_kb("VmRSS") / 1024.0


def loadavg() -> str:
    """The 1/5/15-minute load averages (other users' work makes timings noisy)."""
    try:
        return "/".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "?"


class LoadMeter:
    """CPU that *other* processes use while a block runs, in cores (from /proc/stat minus
    this process's own CPU time): ``with LoadMeter() as m: ...; m.other_cores``."""

    def __enter__(self) -> LoadMeter:
        self.busy0, self.own0, self.t0 = _busy_s(), time.process_time(), time.perf_counter()
        self.other_cores = 0.0
        return self

    def __exit__(self, *exc) -> None:
        wall = max(time.perf_counter() - self.t0, 1e-9)
        own = time.process_time() - self.own0
        self.other_cores = max(0.0, (_busy_s() - self.busy0 - own) / wall)

    def note(self) -> str:
        return f"other processes used {self.other_cores:.1f} cores meanwhile"


def _busy_s() -> float:
    """Busy CPU seconds of all CPUs since boot (user, nice, system, irq, softirq)."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return 0.0
    v += [0] * 8
    return (v[0] + v[1] + v[2] + v[5] + v[6]) / os.sysconf("SC_CLK_TCK")


def fmt(v: float) -> str:
    """A figure for the tables: thousands separated, 3 significant digits or so."""
    a = abs(v)
    if a == 0:
        return "0"
    if a >= 1000:
        return f"{v:,.0f}"
    if a >= 10:
        return f"{v:.1f}"
    if a >= 1:
        return f"{v:.2f}"
    return f"{v:.3f}"


# --- child processes -------------------------------------------------------------------------


class JsonReport:
    """A ``report`` that appends JSON lines to a file (what a child process hands back)."""

    def __init__(self, path: str):
        self.f = open(path, "a")

    def __call__(self, name, value, unit, note="", **extra) -> None:
        rec = {"name": name, "value": float(value), "unit": unit, "note": note, **extra}
        self.f.write(json.dumps(rec) + "\n")
        self.f.flush()

    def close(self) -> None:
        self.f.close()


def read_records(path: str) -> list[dict]:
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def run_child(
    module: str,
    args: list[str],
    *,
    timeout: float = 300.0,
    env: dict | None = None,
    cwd: str | os.PathLike | None = None,
) -> list[dict]:
    """Run ``python -m module *args --out FILE`` (in ``cwd``, default this process's) and
    return the records it wrote.

    The child's stdout/stderr go to this process's stderr. Raises RuntimeError (with the
    tail of its output) when it fails or times out.
    """
    fd, path = tempfile.mkstemp(prefix="ddfg-bench-", suffix=".jsonl")
    os.close(fd)
    try:
        cmd = [sys.executable, "-m", module, *args, "--out", path]
        child_env = {**os.environ, **(env or {})}
        try:
            proc = subprocess.run(
                cmd, env=child_env, capture_output=True, text=True, timeout=timeout, cwd=cwd
            )
        except subprocess.TimeoutExpired as e:
            raise RuntimeError(f"{' '.join(cmd[2:])}: timed out after {timeout:.0f} s") from e
        if proc.stdout:
            sys.stderr.write(proc.stdout)
        if proc.returncode != 0:
            tail = (proc.stderr or "").strip().splitlines()[-15:]
            raise RuntimeError(f"{' '.join(cmd[2:])} exited {proc.returncode}:\n" + "\n".join(tail))
        return read_records(path)
    finally:
        os.unlink(path)


def relay(records: list[dict], report) -> None:
    """Pass a child's records on to ``report``."""
    for r in records:
        report(r["name"], r["value"], r["unit"], r.get("note", ""))


def print_report(width: int = 32, number: str = "14,.1f"):
    """A ``report(name, value, unit, note)`` that prints one aligned line per figure (what
    a bench module's ``main`` hands its ``run`` when started on its own)."""

    def report(name, value, unit, note=""):
        print(f"{name:{width}s} {value:{number}} {unit:12s} {note}")

    return report


def report_stages(report, prefix: str, stages, runs: list[dict], note: str) -> None:
    """Median of each stage (``stages``: (name, what) pairs; ``runs``: name -> ms per run)
    and of their per-run total, as ``{prefix}/stage/<name>_ms``."""
    for name, what in stages:
        report(f"{prefix}/stage/{name}_ms", med([r[name] for r in runs]), "ms", what)
    report(f"{prefix}/stage/total_ms", med([sum(r.values()) for r in runs]), "ms", note)


def report_top_ops(report, name: str, events, calls: int, top: int, per: str) -> float:
    """The ``top`` torch ops by self CPU time of a profile (``events``: key_averages over
    ``calls`` calls), as ``{name}/{op}`` in ms per call (``per``: "act", "update"); returns
    the self CPU total of all ops in microseconds."""
    ops = sorted(
        (e for e in events if e.self_cpu_time_total > 0),
        key=lambda e: e.self_cpu_time_total,
        reverse=True,
    )
    total = sum(e.self_cpu_time_total for e in ops)
    for e in ops[:top]:
        report(
            f"{name}/{e.key}",
            e.self_cpu_time_total / 1e3 / calls,
            f"ms/{'call' if per == 'act' else per}",
            f"self CPU, {100 * e.self_cpu_time_total / total:.0f}% of torch ops; "
            f"{e.count / calls:.0f} calls/{per}",
        )
    return total
