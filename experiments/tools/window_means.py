"""Mean test return per window of env steps: our run dirs beside the paper's seeds.

    python -m experiments.tools.window_means --paper p=-1_r=0 --every 100000 --upto 2000000
        runs/A runs/B

Prints a markdown table: one row per window [k, k + every), one column per run and for the
paper's mean over its distinct seeds (and their range).
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from ddfg.analysis.compare import load_paper, run_curve


def window_mean(curve, lo: int, hi: int) -> float | None:
    v = [x for s, x in curve if lo <= s < hi]
    return statistics.mean(v) if v else None


def table(
    runs: list[str | Path],
    paper: str,
    every: int = 100_000,
    start: int = 0,
    upto: int = 2_000_000,
    labels: list[str] | None = None,
) -> str:
    """The markdown table: a column per run dir (its name, or ``labels``) and the paper's."""
    theirs = load_paper(paper)
    ours = {lab: run_curve(r) for lab, r in zip(labels or [Path(r).name for r in runs], runs)}
    f = lambda x: "" if x is None else f"{x:.1f}"  # noqa: E731
    lines = ["| env steps | " + " | ".join(ours) + " | paper mean (range) |"]
    lines.append("|---" * (len(ours) + 2) + "|")
    for lo in range(start, upto, every):
        hi = lo + every
        p = [m for m in (window_mean(c, lo, hi) for c in theirs.values()) if m is not None]
        pm = f"{statistics.mean(p):.1f} ({min(p):.1f}..{max(p):.1f})" if p else ""
        row = [f(window_mean(c, lo, hi)) for c in ours.values()]
        lines.append(f"| {lo // 1000}k-{hi // 1000}k | " + " | ".join(row) + f" | {pm} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--paper", required=True)
    ap.add_argument("--every", type=int, default=100_000)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--upto", type=int, default=2_000_000)
    args = ap.parse_args(argv)
    print(table(args.runs, args.paper, args.every, args.start, args.upto))


if __name__ == "__main__":
    main()
