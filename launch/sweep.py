"""``ddfg sweep --config SWEEP.yaml``: a grid of independent training runs.

A sweep file names the axes of the grid and the seeds::

    name: hopp-p1-small          # runs go to runs/sweeps/<name>/<run> (or --out DIR)
    config: null                 # a config file every run starts from (optional)
    base: [run.total_env_steps=500000]   # overrides every run gets
    axes:                        # axis -> {label: overrides}; the grid is their product
      algo: {ddfg: [algo.name=ddfg], vdn: [algo.name=vdn]}
      penalty: {p1: [env.penalty=-1]}
      rules:                     # a label may bring its own config file (instead of the
        codes: {config: ../recipes/codes-rules.yaml, overrides: []}   # sweep's)
    seeds: [0, 1]
    max_parallel: 2              # runs at once on this machine (--max-parallel overrides)

Each run is ``ddfg train`` in its own process, named ``<label>-<label>-s<seed>`` (axes in
file order), with its own ports (so processes-mode runs never collide) and its log beside
its directory. A run's config file is its label's (``{config: FILE, overrides: [...]}``,
at most one per run) or else the sweep's ``config``; paths are relative to the sweep file.
The sweep resumes: a finished run (its last metrics line at its budget) is
skipped, an unfinished one resumed with ``--resume``. A run that fails is reported and the
others go on; the exit status is non-zero if any failed. SIGTERM (or Ctrl-C) stops the
sweep: each running run gets SIGTERM and checkpoints, and the next call resumes it.

On a Ray cluster (``--ray-address ADDR``) each run is a Ray task (one CPU: its learner,
the ``ddfg train run.mode=ray`` driver) on whichever node Ray picks, and its actors are Ray
actors placed by Ray. Every node needs the project installed at the same path and the
sweep's folder on a filesystem they share; for actors on other nodes than their learner,
give ``--listen-host 0.0.0.0`` (default: loopback, which pins a run's actors to its node).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ddfg import config as C

LISTEN_BASE, METRICS_BASE = 7700, 9300  # + the run's slot (0 .. max_parallel-1)


@dataclass
class SweepRun:
    name: str
    overrides: list[str]
    seed: int
    total_env_steps: int = 0
    """Its budget (from its config): a run dir whose metrics reached it is done."""
    config: str | None = None
    """The config file it starts from (its label's, else the sweep's)."""


@dataclass
class Sweep:
    name: str
    runs: list[SweepRun]
    max_parallel: int = 1
    out: Path = field(default_factory=Path)


def _as_list(v, where: str) -> list[str]:
    if isinstance(v, str):
        return [v]
    if isinstance(v, list) and all(isinstance(x, str) for x in v):
        return list(v)
    raise C.ConfigError(f"sweep: {where} must be key=value strings, got {v!r}")


def _label(v, where: str, relative_to: Path) -> tuple[str | None, list[str]]:
    """An axis label's (config file or None, overrides): a list of key=value strings, or a
    mapping ``{config: FILE, overrides: [...]}``."""
    if not isinstance(v, dict):
        return None, _as_list(v, where)
    if set(v) - {"config", "overrides"}:
        extra = sorted(set(v) - {"config", "overrides"})
        raise C.ConfigError(f"sweep: {where} has unknown keys {extra} (known: config, overrides)")
    return _resolve(v.get("config"), relative_to), _as_list(v.get("overrides") or [], where)


def _resolve(config, relative_to: Path) -> str | None:
    if config is None:
        return None
    path = Path(config) if Path(config).is_absolute() else relative_to / config
    if not path.is_file():
        raise C.ConfigError(f"sweep: config file not found: {config} (looked for {path})")
    return str(path)


def load_sweep(path: str | Path, out: str | Path | None = None) -> Sweep:
    """The sweep file as its runs; ConfigError naming what is wrong (a run's overrides are
    checked by loading its config, so a typo fails before anything starts)."""
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except FileNotFoundError:
        raise C.ConfigError(f"sweep file not found: {path}") from None
    known = {"name", "config", "base", "axes", "seeds", "max_parallel"}
    if not isinstance(data, dict) or set(data) - known:
        extra = sorted(set(data) - known) if isinstance(data, dict) else data
        raise C.ConfigError(f"sweep {path}: unknown keys {extra} (known: {sorted(known)})")
    name = str(data.get("name") or Path(path).stem)
    base = _as_list(data.get("base") or [], "base")
    axes = data.get("axes") or {}
    if not isinstance(axes, dict) or not all(isinstance(v, dict) and v for v in axes.values()):
        raise C.ConfigError(f"sweep {path}: axes must map each axis to {{label: overrides}}")
    seeds = data.get("seeds", [0])
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) for s in seeds):
        raise C.ConfigError(f"sweep {path}: seeds must be a non-empty list of ints")
    here = Path(path).parent
    config = _resolve(data.get("config"), here)
    runs = []
    choices = [
        [(label, *_label(v, f"axes.{a}.{label}", here)) for label, v in axes[a].items()]
        for a in axes
    ]
    for combo in itertools.product(*choices):
        labels = [str(label) for label, _, _ in combo]
        own = [(str(label), cfg) for label, cfg, _ in combo if cfg is not None]
        if len(own) > 1:
            names = ", ".join(label for label, _ in own)
            raise C.ConfigError(f"sweep {path}: labels {names} each bring a config file")
        over = base + [o for _, _, ovs in combo for o in ovs]
        for seed in seeds:
            run_name = "-".join([*labels, f"s{seed}"])
            run_config = own[0][1] if own else config
            runs.append(SweepRun(run_name, [*over, f"run.seed={seed}"], seed, config=run_config))
    if len({r.name for r in runs}) != len(runs):
        raise C.ConfigError(f"sweep {path}: two runs would share a name (labels repeat)")
    sweep = Sweep(
        name,
        runs,
        max_parallel=int(data.get("max_parallel", 1)),
        out=Path(out) if out else Path("runs") / "sweeps" / name,
    )
    budgets: dict[tuple, int] = {}
    for r in runs:  # every run's config must load (names the bad key before any start);
        # the seed changes no key's validity: one load per grid point
        point = (r.config, *(o for o in r.overrides if not o.startswith("run.seed=")))
        if point not in budgets:
            budgets[point] = C.load_config(r.config, r.overrides).run.total_env_steps
        r.total_env_steps = budgets[point]
    return sweep


def run_state(run_dir: Path, total_env_steps: int) -> str:
    """new (no run yet) | done (its last metrics line reached ``total_env_steps``, the
    sweep's budget for it) | unfinished (a run dir to resume)."""
    if not (run_dir / "config.yaml").exists():
        return "new"
    last = 0
    metrics = run_dir / "metrics.jsonl"
    if metrics.exists():
        for line in metrics.read_text().splitlines():
            try:
                last = max(last, int(json.loads(line).get("env_steps", 0)))
            except (ValueError, AttributeError):
                continue  # a torn last line of a killed run
    return "done" if last >= total_env_steps else "unfinished"


def _command(
    sweep: Sweep,
    run: SweepRun,
    slot: int,
    resume: bool,
    ray_address: str | None = None,
    host: str = "127.0.0.1",
    port_base: int = LISTEN_BASE,
) -> list[str]:
    """The ``ddfg train`` arguments of one run (after ``python -m launch.cli``)."""
    cmd = ["train"]
    if run.config:
        cmd += ["--config", run.config]
    if resume:
        cmd.append("--resume")
    if ray_address:
        cmd += ["--ray-address", ray_address, "run.mode=ray"]
    ports = [  # first: the sweep's own overrides may set them otherwise (metrics.port=0)
        f"transport.listen=tcp/{host}:{port_base + slot}",
        f"metrics.port={port_base - LISTEN_BASE + METRICS_BASE + slot}",
    ]
    return cmd + [*ports, *run.overrides, f"run.dir={sweep.out / run.name}", "run.progress=false"]


def _spawn(args: list[str], log_path: str, cwd: str) -> subprocess.Popen:
    """``python -m launch.cli <args>``, its output appended to ``log_path``."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with open(log_path, "ab") as log:
        cmd = [sys.executable, "-m", "launch.cli", *args]
        return subprocess.Popen(cmd, stdout=log, stderr=log, cwd=cwd, env=env)


def _train_process(args: list[str], log_path: str, cwd: str) -> int:
    """A Ray task's body: ``_spawn`` to the end (a cancelled task stops its run, which
    checkpoints on SIGTERM)."""
    p = _spawn(args, log_path, cwd)
    try:
        return p.wait()
    except BaseException:
        p.terminate()
        p.wait(timeout=120)
        raise


def run_sweep(
    sweep: Sweep,
    *,
    max_parallel: int | None = None,
    poll_s: float = 1.0,
    ray_address: str | None = None,
    listen_host: str = "127.0.0.1",
    port_base: int = LISTEN_BASE,
) -> dict:
    """Run the sweep's runs that are not done, at most ``max_parallel`` at once (on this
    machine, or as Ray tasks with ``ray_address``); returns {run name: "skipped" | "done"
    | "failed (rc N)"} and prints one line per event. Run ``slot`` (0 .. K-1) listens on
    ``port_base + slot`` and serves metrics ``METRICS_BASE - LISTEN_BASE`` above it."""
    k = max(1, int(max_parallel or sweep.max_parallel))
    sweep.out = sweep.out.resolve()
    sweep.out.mkdir(parents=True, exist_ok=True)
    todo, result = [], {}
    for r in sweep.runs:
        state = run_state(sweep.out / r.name, r.total_env_steps)
        if state == "done":
            result[r.name] = "skipped"
            print(f"sweep {sweep.name}: {r.name} done already, skipped", flush=True)
        else:
            todo.append((r, state == "unfinished"))
    pool = _RayPool(ray_address) if ray_address else _ProcessPool()
    running: dict[int, tuple[SweepRun, object]] = {}
    cwd = str(Path.cwd())
    try:
        while todo or running:
            for slot in range(k):
                if slot not in running and todo:
                    r, resume = todo.pop(0)
                    args = _command(sweep, r, slot, resume, ray_address, listen_host, port_base)
                    running[slot] = (r, pool.start(args, str(sweep.out / f"{r.name}.log"), cwd))
                    how = "resumed" if resume else "started"
                    print(f"sweep {sweep.name}: {r.name} {how}", flush=True)
            for slot, (r, job) in list(running.items()):
                rc = pool.poll(job)
                if rc is not None:
                    del running[slot]
                    result[r.name] = "done" if rc == 0 else f"failed (rc {rc})"
                    print(f"sweep {sweep.name}: {r.name} {result[r.name]}", flush=True)
            if running:
                pool.wait([job for _, job in running.values()], poll_s)
    finally:  # Ctrl-C: stop what runs (each checkpoints on SIGTERM; the next call resumes)
        with _signals_ignored():  # a second Ctrl-C must not orphan the runs being stopped
            pool.stop([job for _, job in running.values()])
    return result


@contextlib.contextmanager
def _signals_ignored():
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in old:
        signal.signal(s, signal.SIG_IGN)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


class _ProcessPool:
    """Runs as child processes of this one."""

    def start(self, args: list[str], log: str, cwd: str) -> subprocess.Popen:
        return _spawn(args, log, cwd)

    def poll(self, p: subprocess.Popen) -> int | None:
        return p.poll()

    def wait(self, jobs, timeout_s: float) -> None:
        time.sleep(timeout_s)

    def stop(self, jobs) -> None:
        for p in jobs:
            p.terminate()
        for p in jobs:
            p.wait()


class _RayPool:
    """Runs as Ray tasks (``_train_process`` on a node Ray picks, one CPU)."""

    def __init__(self, address: str):
        import ray

        self.ray = ray
        ray.init(address=address, log_to_driver=False)
        self.task = ray.remote(num_cpus=1, max_retries=0)(_train_process)

    def start(self, args: list[str], log: str, cwd: str):
        return self.task.remote(args, log, cwd)

    def poll(self, ref) -> int | None:
        ready, _ = self.ray.wait([ref], timeout=0)
        if not ready:
            return None
        try:
            return int(self.ray.get(ref))
        except Exception:  # the task itself failed (its node lost, say)
            return -1

    def wait(self, refs, timeout_s: float) -> None:
        self.ray.wait(list(refs), num_returns=1, timeout=timeout_s)

    def stop(self, refs) -> None:
        for ref in refs:
            self.ray.cancel(ref)  # KeyboardInterrupt in the task: it stops its run
        for ref in refs:
            try:
                self.ray.get(ref, timeout=150)
            except Exception:
                pass
        self.ray.shutdown()
