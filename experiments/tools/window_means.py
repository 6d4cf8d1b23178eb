"""Mean test return per window of env steps: our run dirs beside the paper's seeds.

    python scripts/window_means.py --paper p=-1_r=0 --every 100000 --upto 2000000 runs/A runs/B

Prints a markdown table: one row per window [k, k + every), one column per run and for the
paper's mean over its distinct seeds (and their range).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ddfg.analysis.compare import load_paper, run_curve  # noqa: E402


def window_mean(curve, lo: int, hi: int) -> float | None:
    v = [x for s, x in curve if lo <= s < hi]
    return statistics.mean(v) if v else None


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--paper", required=True)
    ap.add_argument("--every", type=int, default=100_000)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--upto", type=int, default=2_000_000)
    args = ap.parse_args()
    paper = load_paper(args.paper)
    ours = {Path(r).name: run_curve(r) for r in args.runs}
    f = lambda x: "" if x is None else f"{x:.1f}"  # noqa: E731
    print("| env steps | " + " | ".join(ours) + " | paper mean (range) |")
    print("|---" * (len(ours) + 2) + "|")
    for lo in range(args.start, args.upto, args.every):
        hi = lo + args.every
        p = [m for m in (window_mean(c, lo, hi) for c in paper.values()) if m is not None]
        pm = f"{statistics.mean(p):.1f} ({min(p):.1f}..{max(p):.1f})" if p else ""
        row = [f(window_mean(c, lo, hi)) for c in ours.values()]
        print(f"| {lo // 1000}k-{hi // 1000}k | " + " | ".join(row) + f" | {pm} |")


if __name__ == "__main__":
    main()
