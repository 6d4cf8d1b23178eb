"""Run the bench modules and write ``docs/benchmarks.md`` (what ``make bench`` runs).

Each module ``bench.<name>`` has ``run(report)``; it records figures with
``report(name, value, unit, note="")`` and may declare ``TARGETS = {name: ("<=" | ">=",
value)}`` (a ``target=`` keyword to ``report`` works too). Every module runs in a fresh child
process (``python -m bench.run_all --child NAME``), so torch/numba thread settings, imports
and memory of one module never leak into the next; the child hands its figures back as JSON
lines. The document gets a header describing the machine, then one table per module.

    python -m bench.run_all                  # every module, rewrites docs/benchmarks.md
    python -m bench.run_all --only policy    # one module (repeatable); its section is
                                             # replaced, the other sections are kept
    python -m bench.run_all --no-write       # print only
    python -m bench.run_all --quiet-wait 120 # shared machine: wait for idle before each
    python -m bench.run_all --baseline c9a2fa3 --only update   # side by side with a rev

The figures kept in the document (a JSON comment at its end) let ``--only`` re-render the
other sections unchanged. Timings are wall-clock medians on a possibly shared machine: each
section says how much CPU other processes used while it ran.
"""

from __future__ import annotations

import argparse
import ast
import datetime as _dt
import importlib
import json
import os
import platform
import re
import resource
import sys
import time
from importlib import metadata
from pathlib import Path

from bench import side_by_side
from bench.common import JsonReport, fmt, run_child

MODULES = [
    "bench_env",
    "bench_maxplus",
    "bench_policy",
    "bench_update",
    "bench_memory",
    "bench_replay_store",
    "bench_baselines",
    "bench_envs",
    "bench_smax",
    "bench_service",
]
TITLES = {
    "bench_env": "Env stepping (numba batch HO-PP vs the PettingZoo env)",
    "bench_maxplus": "Max-plus kernels (learner batch and actor batch)",
    "bench_policy": "Action selection (DDFGPolicy.act, 16 envs, 1 torch thread)",
    "bench_update": "Learner steps (DDFG.update, graph_update, train_round)",
    "bench_memory": "Replay memory (5,000-episode Q buffer)",
    "bench_replay_store": "The Q replay on disk (replay.persist): update rate, bytes, reload",
    "bench_baselines": "Baselines: action selection and one update on HO-PP, beside DDFG",
    "bench_envs": "Other environments: env steps/s alone and while training",
    "bench_smax": "SMAX 3s5z: env steps/s on one core (8 and 32 envs) and the training rate",
    "bench_service": "End to end: processes mode over Zenoh (learner + 1, 2, 4 actors)",
    "bench_soak": "Soak: 30 minutes of processes mode with 4 actors",
}
# run only when asked (--only): longer than a bench run should be
OPTIONAL = ["bench_soak"]
TIMEOUTS = {"bench_soak": 2400.0}
TOTAL_TARGET_S = 1200.0  # the end-to-end service runs take ~9 of it
MODULE_TIMEOUT_S = 900.0
ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUTPUT = ROOT / "docs" / "benchmarks.md"
DATA_TAG = "bench-data:"


# --- child: run one module -------------------------------------------------------------------


def run_module_here(name: str, out: str) -> None:
    """Import ``bench.<name>`` and call its ``run(report)``, records to ``out`` as JSON."""
    sink = JsonReport(out)
    mod = importlib.import_module(f"bench.{name}")
    targets = dict(getattr(mod, "TARGETS", {}) or {})

    def report(fig, value, unit, note="", target=None):
        target = target or targets.get(fig)
        extra = {"target": list(target)} if target else {}
        sink(fig, value, unit, note, **extra)

    try:
        mod.run(report)
    finally:
        sink.close()


# --- parent ----------------------------------------------------------------------------------


def _cpu_ticks() -> tuple[int, int]:
    """(busy, steal) jiffies of all CPUs from /proc/stat."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    user, nice, system, _idle, _iowait, irq, softirq, steal = (v + [0] * 8)[:8]
    return user + nice + system + irq + softirq, steal


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_module(name: str) -> dict:
    """Run one module in a child; its records plus wall time and the machine's other load."""
    hz = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    busy0, steal0 = _cpu_ticks()
    own0 = _children_cpu_s()
    load0 = _loadavg()
    started = _dt.datetime.now().astimezone()
    t0 = time.perf_counter()
    error = None
    try:
        records = run_child(
            "bench.run_all", ["--child", name], timeout=TIMEOUTS.get(name, MODULE_TIMEOUT_S)
        )
    except RuntimeError as e:
        records, error = [], str(e)
    wall = time.perf_counter() - t0
    busy1, steal1 = _cpu_ticks()
    own = _children_cpu_s() - own0
    other = max(0.0, (busy1 - busy0) / hz - own) / max(wall, 1e-9)
    return {
        "module": name,
        "records": records,
        "error": error,
        "wall_s": wall,
        "started": started.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "own_cpu_s": own,
        "other_cores": other,
        "steal_cores": (steal1 - steal0) / hz / max(wall, 1e-9),
        "load": f"{load0} -> {_loadavg()}",
    }


def wait_for_quiet(max_wait_s: float, threshold: float = 0.3, window_s: float = 2.0) -> float:
    """Wait (at most ``max_wait_s``) until other processes use < ``threshold`` cores over a
    ``window_s`` window; returns the load last seen."""
    hz = os.sysconf("SC_CLK_TCK")
    deadline = time.perf_counter() + max_wait_s
    while True:
        b0 = _cpu_ticks()[0]
        time.sleep(window_s)
        load = (_cpu_ticks()[0] - b0) / hz / window_s
        if load < threshold or time.perf_counter() >= deadline:
            return load


def _loadavg() -> str:
    try:
        return "/".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "?"


def machine() -> dict:
    """CPU model, cores, RAM, versions and date, for the header."""
    model = "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    ram = "?"
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                ram = f"{int(line.split()[1]) / 2**20:.1f} GiB"
                break
    except OSError:
        pass

    def version(pkg: str) -> str:
        try:
            return metadata.version(pkg)
        except metadata.PackageNotFoundError:
            return "not installed"

    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = os.cpu_count()
    return {
        "cpu": model,
        "cores": f"{os.cpu_count()} logical ({affinity} usable by this process)",
        "ram": ram,
        "os": f"{platform.system()} {platform.release()} {platform.machine()}",
        "python": platform.python_version(),
        "torch": version("torch"),
        "numpy": version("numpy"),
        "numba": version("numba"),
        "jax": f"{version('jax')} (jaxmarl {version('jaxmarl')})",
        "date": _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M:%S %Z"),
    }


# --- rendering -------------------------------------------------------------------------------


def check(rec: dict) -> tuple[str, str]:
    """(target text, status) of a record."""
    target = rec.get("target")
    if not target:
        return "", ""
    op, bound = target[0], float(target[1])
    ok = rec["value"] <= bound if op == "<=" else rec["value"] >= bound
    return f"{op} {fmt(bound)} {rec['unit']}", "met" if ok else "**missed**"


def _cell(s: str) -> str:
    return str(s).replace("|", "\\|").replace("\n", " ")


def describe(name: str) -> str:
    """``bench/<name>.py``'s docstring without its command lines, read without importing."""
    try:
        doc = ast.get_docstring(ast.parse((Path(__file__).parent / f"{name}.py").read_text()))
    except (OSError, SyntaxError):
        return ""
    paras = [p for p in (doc or "").split("\n\n") if p.strip() and not p.startswith("    ")]
    return " ".join(" ".join(paras).split()).replace("``", "`")


def render_section(res: dict) -> list[str]:
    name = res["module"]
    out = [f"## {name}: {TITLES.get(name, '')}".rstrip(": "), ""]
    what = describe(name)
    if what:
        out += [what, ""]
    out.append(
        f"Ran {res['started']}, wall {res['wall_s']:.1f} s; while it ran, other processes "
        f"used about {res['other_cores']:.2f} cores (steal {res['steal_cores']:.2f}; load "
        f"average {res['load']})."
    )
    out.append("")
    if res["error"]:
        out += ["**Failed:**", "", "```", res["error"], "```", ""]
    if res["records"]:
        out += [
            "| figure | value | unit | target | met/missed | note |",
            "|---|---:|---|---|---|---|",
        ]
        for r in res["records"]:
            target, status = check(r)
            out.append(
                f"| `{_cell(r['name'])}` | {fmt(r['value'])} | {_cell(r['unit'])} | "
                f"{_cell(target)} | {status} | {_cell(r.get('note', ''))} |"
            )
        out.append("")
    return out


def render(info: dict, results: dict[str, dict]) -> str:
    order = [m for m in MODULES if m in results] + [m for m in results if m not in MODULES]
    # the target is a plain `make bench`'s: optional modules (the soak) are timed apart
    plain = [m for m in order if m not in OPTIONAL]
    total = sum(results[m]["wall_s"] for m in plain)
    extra = "".join(f"; {m} {results[m]['wall_s']:.0f} s besides" for m in order if m in OPTIONAL)
    lines = [
        "# Benchmarks",
        "",
        "Generated by `python -m bench.run_all` (`make bench`); rerun it rather than editing "
        "this file. `python -m bench.run_all --only NAME` reruns one section.",
        "",
        "| machine | |",
        "|---|---|",
        f"| CPU | {_cell(info['cpu'])} |",
        f"| cores | {info['cores']} |",
        f"| RAM | {info['ram']} |",
        f"| OS | {_cell(info['os'])} |",
        f"| Python | {info['python']} |",
        f"| torch | {info['torch']} |",
        f"| numpy | {info['numpy']} |",
        f"| numba | {info['numba']} |",
        f"| jax | {info.get('jax', '?')} |",
        f"| date | {info['date']} |",
        f"| total wall time | {total:.0f} s over {len(plain)} module(s) of `make bench` "
        f"(target < {TOTAL_TARGET_S:.0f} s: {'met' if total < TOTAL_TARGET_S else 'missed'})"
        f"{extra} |",
        "",
        "Timings are wall-clock medians (spread in the notes). The machine may be shared: "
        "each section gives the CPU other processes used meanwhile; figures taken under "
        "load, multi-threaded ones above all, read high.",
        "",
    ]
    summary = [(m, r) for m in order for r in results[m]["records"] if r.get("target")]
    if summary:
        lines += [
            "## Targets",
            "",
            "| figure | value | target | met/missed |",
            "|---|---:|---|---|",
        ]
        for _, r in summary:
            target, status = check(r)
            lines.append(
                f"| `{_cell(r['name'])}` | {fmt(r['value'])} {_cell(r['unit'])} | "
                f"{_cell(target)} | {status} |"
            )
        lines.append("")
    failed = [m for m in order if results[m]["error"]]
    if failed:
        lines += [f"Failed modules: {', '.join(failed)} (see their sections).", ""]
    for m in order:
        lines += render_section(results[m])
    data = {"machine": info, "results": results}
    lines += [f"<!-- {DATA_TAG} {json.dumps(data, separators=(',', ':'))} -->", ""]
    return "\n".join(lines)


def load_previous(path: Path) -> dict[str, dict]:
    """The results stored in an earlier document (for ``--only``); {} if none."""
    try:
        text = path.read_text()
    except OSError:
        return {}
    m = re.search(r"<!-- " + re.escape(DATA_TAG) + r" (.*) -->", text)
    if not m:
        return {}
    try:
        return dict(json.loads(m.group(1)).get("results", {}))
    except (ValueError, AttributeError):
        return {}


def _resolve(name: str) -> str:
    mod = name if name.startswith("bench_") else f"bench_{name}"
    if mod not in MODULES + OPTIONAL:
        raise SystemExit(f"unknown bench module {name!r}; known: {', '.join(MODULES + OPTIONAL)}")
    return mod


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Run the benchmarks, write docs/benchmarks.md.")
    ap.add_argument(
        "--only",
        action="append",
        metavar="NAME",
        help="run only this module (bench_policy or policy); repeatable",
    )
    ap.add_argument("--output", type=Path, default=DEFAULT_OUTPUT, help="markdown to write")
    ap.add_argument("--no-write", action="store_true", help="print the figures only")
    ap.add_argument(
        "--quiet-wait",
        type=float,
        default=0.0,
        metavar="S",
        help="before each module, wait up to S seconds for the machine to be "
        "idle (other processes < 0.3 cores); for shared machines",
    )
    ap.add_argument(
        "--baseline",
        metavar="REV",
        help="run the modules side by side on a git worktree of REV and on the working "
        "tree, alternating, and write their ratios (bench/side_by_side.py)",
    )
    ap.add_argument(
        "--rounds",
        type=int,
        default=2,
        metavar="R",
        help="with --baseline: runs of each module per tree (default 2)",
    )
    ap.add_argument("--child", metavar="NAME", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        run_module_here(_resolve(args.child), args.out)
        return 0

    names = [_resolve(n) for n in args.only] if args.only else list(MODULES)
    if args.baseline:
        return _side_by_side(args, names)
    results = load_previous(args.output)
    if not args.only:  # a full run redoes every section but the optional ones' (kept)
        results = {k: v for k, v in results.items() if k in OPTIONAL}
    t_all = time.perf_counter()
    for i, name in enumerate(names, 1):
        if args.quiet_wait > 0:
            load = wait_for_quiet(args.quiet_wait)
            print(f"  machine load before {name}: {load:.2f} cores", file=sys.stderr)
        print(f"[{i}/{len(names)}] {name} ...", file=sys.stderr, flush=True)
        res = run_module(name)
        results[name] = res
        for r in res["records"]:
            target, status = check(r)
            extra = f"  [{target}: {status.strip('*')}]" if target else ""
            print(f"  {r['name']:48s} {fmt(r['value']):>10s} {r['unit']}{extra}", flush=True)
        if res["error"]:
            print(f"  FAILED: {res['error']}", file=sys.stderr, flush=True)
        print(
            f"  ({res['wall_s']:.1f} s, other load {res['other_cores']:.2f} cores)",
            file=sys.stderr,
            flush=True,
        )
    print(f"total {time.perf_counter() - t_all:.1f} s", file=sys.stderr)
    if not args.no_write:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        doc = render(machine(), results)
        try:  # keep the last side-by-side section (make bench BASELINE=...)
            kept = side_by_side.existing(args.output.read_text())
        except OSError:
            kept = None
        args.output.write_text(side_by_side.splice(doc, kept) if kept else doc)
        print(f"wrote {args.output}", file=sys.stderr)
    return 1 if any(results[n]["error"] for n in names) else 0


def _side_by_side(args, names: list[str]) -> int:
    if args.rounds < 1:
        raise SystemExit("--rounds: must be >= 1")
    if args.quiet_wait > 0:
        wait_for_quiet(args.quiet_wait)
    res = side_by_side.run(
        names,
        args.baseline,
        args.rounds,
        TIMEOUTS,
        MODULE_TIMEOUT_S,
        log=lambda m: print(m, file=sys.stderr, flush=True),
    )
    for name, m in res["modules"].items():
        for r in m["rows"]:
            ratio = "" if r["better"] is None else f"x{r['better']:.2f}"
            print(
                f"  {r['name']:48s} {fmt(r['base']):>10s} -> {fmt(r['new']):>10s} "
                f"{r['unit']} {ratio}",
                flush=True,
            )
        for e in m["errors"]:
            print(f"  FAILED {name}: {e}", file=sys.stderr, flush=True)
    if not args.no_write:
        try:
            doc = args.output.read_text()
        except OSError:
            doc = "# Benchmarks\n"
        args.output.write_text(side_by_side.splice(doc, side_by_side.render(res, machine())))
        print(f"wrote the side-by-side section of {args.output}", file=sys.stderr)
    return 1 if any(m["errors"] for m in res["modules"].values()) else 0


if __name__ == "__main__":
    sys.exit(main())
