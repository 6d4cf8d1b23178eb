"""``ddfg sweep --config SWEEP.yaml``: a grid of independent training runs.

A sweep file names the axes of the grid and the seeds::

    name: hopp-p1-small          # runs go to runs/sweeps/<name>/<run> (or --out DIR)
    config: null                 # a config file every run starts from (optional)
    base: [run.total_env_steps=500000]   # overrides every run gets
    axes:                        # axis -> {label: overrides}; the grid is their product
      algo: {ddfg: [algo.name=ddfg], vdn: [algo.name=vdn]}
      penalty: {p1: [env.penalty=-1]}
    seeds: [0, 1]
    max_parallel: 2              # runs at once on this machine (--max-parallel overrides)

Each run is ``ddfg train`` in its own process, named ``<label>-<label>-s<seed>`` (axes in
file order), with its own ports (so processes-mode runs never collide) and its log beside
its directory. The sweep resumes: a finished run (its last metrics line at its budget) is
skipped, an unfinished one resumed with ``--resume``. A run that fails is reported and the
others go on; the exit status is non-zero if any failed.
"""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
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


@dataclass
class Sweep:
    name: str
    runs: list[SweepRun]
    config: str | None = None
    max_parallel: int = 1
    out: Path = field(default_factory=Path)


def _as_list(v, where: str) -> list[str]:
    if isinstance(v, str):
        return [v]
    if isinstance(v, list) and all(isinstance(x, str) for x in v):
        return list(v)
    raise C.ConfigError(f"sweep: {where} must be key=value strings, got {v!r}")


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
    runs = []
    choices = [
        [(label, _as_list(v, f"axes.{a}.{label}")) for label, v in axes[a].items()] for a in axes
    ]
    for combo in itertools.product(*choices):
        labels = [str(label) for label, _ in combo]
        over = base + [o for _, ovs in combo for o in ovs]
        for seed in seeds:
            run_name = "-".join([*labels, f"s{seed}"])
            runs.append(SweepRun(run_name, [*over, f"run.seed={seed}"], seed))
    if len({r.name for r in runs}) != len(runs):
        raise C.ConfigError(f"sweep {path}: two runs would share a name (labels repeat)")
    config = data.get("config")
    if config is not None:
        config = str((Path(path).parent / config) if not Path(config).is_absolute() else config)
    sweep = Sweep(
        name,
        runs,
        config=config,
        max_parallel=int(data.get("max_parallel", 1)),
        out=Path(out) if out else Path("runs") / "sweeps" / name,
    )
    for r in runs:  # every run's config must load (names the bad key before any start)
        r.total_env_steps = C.load_config(sweep.config, r.overrides).run.total_env_steps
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


def _command(sweep: Sweep, run: SweepRun, slot: int, resume: bool) -> list[str]:
    cmd = [sys.executable, "-m", "launch.cli", "train"]
    if sweep.config:
        cmd += ["--config", sweep.config]
    if resume:
        cmd.append("--resume")
    ports = [  # first: the sweep's own overrides may set them otherwise (metrics.port=0)
        f"transport.listen=tcp/127.0.0.1:{LISTEN_BASE + slot}",
        f"metrics.port={METRICS_BASE + slot}",
    ]
    return cmd + [*ports, *run.overrides, f"run.dir={sweep.out / run.name}", "run.progress=false"]


def run_sweep(sweep: Sweep, *, max_parallel: int | None = None, poll_s: float = 1.0) -> dict:
    """Run the sweep's runs that are not done, at most ``max_parallel`` at once; returns
    {run name: "skipped" | "done" | "failed (rc N)"} and prints one line per event."""
    k = max(1, int(max_parallel or sweep.max_parallel))
    sweep.out.mkdir(parents=True, exist_ok=True)
    todo, result = [], {}
    for r in sweep.runs:
        state = run_state(sweep.out / r.name, r.total_env_steps)
        if state == "done":
            result[r.name] = "skipped"
            print(f"sweep {sweep.name}: {r.name} done already, skipped", flush=True)
        else:
            todo.append((r, state == "unfinished"))
    running: dict[int, tuple[SweepRun, subprocess.Popen]] = {}
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    try:
        while todo or running:
            for slot in range(k):
                if slot not in running and todo:
                    r, resume = todo.pop(0)
                    log = open(sweep.out / f"{r.name}.log", "ab")
                    p = subprocess.Popen(
                        _command(sweep, r, slot, resume), stdout=log, stderr=log, env=env
                    )
                    log.close()
                    running[slot] = (r, p)
                    how = "resumed" if resume else "started"
                    print(f"sweep {sweep.name}: {r.name} {how} (pid {p.pid})", flush=True)
            for slot, (r, p) in list(running.items()):
                rc = p.poll()
                if rc is not None:
                    del running[slot]
                    result[r.name] = "done" if rc == 0 else f"failed (rc {rc})"
                    print(f"sweep {sweep.name}: {r.name} {result[r.name]}", flush=True)
            if running:
                time.sleep(poll_s)
    finally:  # Ctrl-C: stop what runs (each checkpoints on SIGTERM; the next call resumes)
        for _, p in running.values():
            p.terminate()
        for _, p in running.values():
            p.wait()
    return result
