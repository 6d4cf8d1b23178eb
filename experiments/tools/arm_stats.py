"""The fidelity table's figures for run dirs: first env step with a test return > 10 and
> 30, the mean of evaluations in [250k, 300k], the last-5% statistic, the share of
evaluations at exactly 0 in [50k, 300k] (the "never catch" lock-in), graph entropy.

    python -m experiments.tools.arm_stats runs/A runs/B ...
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def stats(run_dir: Path, max_steps: int | None = None) -> dict:
    """``max_steps``: read the run as if it had stopped there (a run resumed past an arm's
    budget reads as the arm's)."""
    rows = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines() if x]
    if max_steps is not None:
        rows = [r for r in rows if r["env_steps"] <= max_steps]
    ev = [(r["env_steps"], r["test_return_mean"]) for r in rows if "test_return_mean" in r]
    first = {t: next((s for s, v in ev if v > t), None) for t in (10, 30)}
    win = [v for s, v in ev if 250_000 <= s <= 300_000]
    mid = [v for s, v in ev if 50_000 <= s <= 300_000]
    n5 = max(1, round(0.05 * len(ev)))
    ent = [(r["env_steps"], r["graph_entropy"]) for r in rows if "graph_entropy" in r]
    return {
        "run": run_dir.name,
        "steps": ev[-1][0] if ev else 0,
        "first>10": first[10],
        "first>30": first[30],
        "mean250-300k": round(sum(win) / len(win), 1) if win else None,
        "last5%": round(sum(v for _, v in ev[-n5:]) / n5, 1) if ev else None,
        "best": max((v for _, v in ev), default=None),
        # the "never catch" lock-in: evaluations at exactly 0 between 50k and 300k
        "zero_share_50-300k": round(sum(v == 0 for v in mid) / len(mid), 2) if mid else None,
        "entropy_last": round(ent[-1][1], 2) if ent else None,
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--max-steps", type=int, help="read each run as if it stopped there")
    args = ap.parse_args(argv)
    for d in args.runs:
        print(json.dumps(stats(d, args.max_steps)))


if __name__ == "__main__":
    main()
