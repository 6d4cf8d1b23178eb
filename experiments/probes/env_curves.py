"""20k-env-step DDFG runs (``run.mode=local``, default DDFG settings, each env's YAML) on
the four real environments, with their test-return curves and wall times.

Writes ``docs/figures/env_<name>_20k.png`` per env, each run's metrics into the study
archive ``experiments/results/envs-20k.tar.gz`` (as ``envs-20k/<name>/metrics.jsonl``) and
a table of wall times and returns into docs/results.md between the ``env-runs`` markers.

    python -m experiments.probes.env_curves            # pursuit, mpe_spread, lbf, rware
    python -m experiments.probes.env_curves --envs lbf --steps 5000
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from ddfg import config as C
from ddfg.analysis.plot import plot_runs
from ddfg.records import read_jsonl
from experiments.tools import results
from experiments.tools.doc_sections import replace_section
from launch.local import train_local

ROOT = Path(__file__).resolve().parents[2]
ENVS = ("pursuit", "mpe_spread", "lbf", "rware")
STUDY = "envs-20k"
FIGURES = ROOT / "docs" / "figures"
DOC = ROOT / "docs" / "results.md"
BEGIN, END = "<!-- env-runs:begin -->", "<!-- env-runs:end -->"


def one(name: str, steps: int, tmp: Path) -> dict:
    run_dir = tmp / name
    cfg = C.load_config(
        None,
        [
            f"env.name={name}",
            "run.mode=local",
            "run.progress=false",
            f"run.total_env_steps={steps}",
            f"run.dir={run_dir}",
            "metrics.port=0",
        ],
    )
    t = time.perf_counter()
    train_local(cfg)
    wall = time.perf_counter() - t
    rows = read_jsonl(run_dir / "metrics.jsonl")
    evals = [r for r in rows if "test_return_mean" in r]
    results.pack(STUDY, [run_dir])
    plot_runs([run_dir], FIGURES / f"env_{name}_20k.png")
    return {
        "env": name,
        "steps": rows[-1]["env_steps"],
        "wall_s": round(wall, 1),
        "first": evals[0]["test_return_mean"],
        "last": evals[-1]["test_return_mean"],
        "best": max(r["test_return_mean"] for r in evals),
        "n_agents": cfg.env.n_agents,
        "max_steps": cfg.env.max_steps,
        "n_factors": cfg.algo.factor_count(cfg.env.n_agents),
    }


def write(rows: list[dict]) -> None:
    lines = [
        "| env | N | episode limit | M | env steps | wall s | env steps/s | test return "
        "first -> last (best) | curve |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| `{r['env']}` | {r['n_agents']} | {r['max_steps']} | {r['n_factors']} | "
            f"{r['steps']:,} | {r['wall_s']:.0f} | {r['steps'] / r['wall_s']:.0f} | "
            f"{r['first']:.2f} -> {r['last']:.2f} ({r['best']:.2f}) | "
            f"[png](figures/env_{r['env']}_20k.png) |"
        )
    replace_section(DOC, BEGIN, END, "\n".join(lines), title="# Learning results")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--envs", nargs="*", default=list(ENVS))
    p.add_argument("--steps", type=int, default=20_000)
    p.add_argument("--no-write", action="store_true")
    args = p.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="ddfg-envs-") as tmp:
        for name in args.envs:
            r = one(name, args.steps, Path(tmp))
            print(json.dumps(r), flush=True)
            rows.append(r)
    if not args.no_write:
        write(rows)


if __name__ == "__main__":
    main()
