"""The arms table of experiments/log.md §2 (the plateau arms at p = -1, 300k) and their
curves over the paper's (experiments/figures/fidelity_p-1_300k.png).

    python -m experiments.tools.fidelity_table            # from runs/NAME, packs them too
    python -m experiments.tools.fidelity_table --results  # from experiments/results/

From run dirs it first packs their metrics into the study's archive (plateau-300k), so the
table and the figure survive the run dirs; ``experiments.tools.figures`` regenerates both
from that archive.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ddfg.analysis.compare import compare
from experiments.tools import results
from experiments.tools.arm_stats import stats
from experiments.tools.doc_sections import replace_section

ROOT = Path(__file__).resolve().parents[2]
STUDY = "plateau-300k"
LOG = ROOT / "experiments" / "log.md"
FIGURE = ROOT / "experiments" / "figures" / "fidelity_p-1_300k.png"
BEGIN, END = "<!-- arms-table -->", "<!-- /arms-table -->"

# (label, what it sets over the default, run dirs[, the arm's budget where a run went on])
ARMS = [
    (
        "uniform graph",
        "`algo.graph_policy=random` (the default graph), plain MSE (`algo.td_over_weight=1`)",
        ["uni-p1-s1", "uni-p1-s2"],
    ),
    (
        "uniform + the 914fbee Q path",
        "... `algo.cp_root=false algo.v_shared_rnn=true`",
        ["fbee-q-s1", "fbee-q-s2"],
    ),
    ("uniform + plain-sum Q_tot", "... `algo.qtot_scaling=sum`", ["sum-uni-s1"]),
    (
        "paper-code, our max-plus",
        "`--config paper-code.yaml` (processes mode, 2 x 16 envs), "
        "`algo.maxplus_variant=exact`, the old warm-up rule",
        ["paper-code-s1"],
    ),
    (
        "paper-code, its max-plus acting",
        "`--config paper-code.yaml` (processes mode), `algo.maxplus_variant=paper_code_acting`",
        ["pcv3-s1", "pcv3-s2"],
    ),
    (
        "paper-code, one env stepped synchronously",
        "`--config paper-code.yaml` as it is (local mode, 1 env), "
        "`algo.maxplus_variant=paper_code_acting`; stopped at 116k / 86k",
        ["pcloc-s1", "pcloc-s2"],
    ),
    (
        "uniform + optimistic Q loss",
        "`algo.td_over_weight=0.1` (the default now)",
        ["opt01-s0", "opt01-s1", "opt01-s2"],
        301_000,  # seed 2 was run on to 835k (§4.1); the arm is its first 300k (+ the last eval)
    ),
]


def k(x):
    return "never" if x is None else f"{x / 1000:.0f}k"


def table(base: Path, figure: Path | None = FIGURE) -> str:
    """The section's text from the run dirs ``base/NAME`` (those present), and the figure."""
    rows = [
        "| arm | settings | seeds | budget | first > 10 | first > 30 | mean 250k-300k | "
        "best | evaluations at exactly 0, 50k-300k |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    groups = {}
    for label, what, runs, *budget in ARMS:
        dirs = [base / r for r in runs if (base / r / "metrics.jsonl").exists()]
        if not dirs:
            continue
        st = [stats(d, *budget) for d in dirs]
        seeds = ", ".join(d.name.rsplit("-s", 1)[1] for d in dirs)
        rows.append(
            f"| {label} | {what} | {seeds} | {', '.join(k(s['steps']) for s in st)} | "
            f"{', '.join(k(s['first>10']) for s in st)} | "
            f"{', '.join(k(s['first>30']) for s in st)} | "
            f"{', '.join(str(s['mean250-300k']) for s in st)} | "
            f"{', '.join(str(s['best']) for s in st)} | "
            f"{', '.join(str(s['zero_share_50-300k']) for s in st)} |"
        )
        groups[label] = dirs
    cmp = compare(groups, "p=-1_r=0", out=figure, max_steps=300_000)
    return (
        f"{chr(10).join(rows)}\n\nThe paper's statistic at the same budget (`ddfg compare "
        f"--paper p=-1_r=0 --max-steps 300000 --group ...`; "
        f"`experiments/figures/fidelity_p-1_300k.png`: mean and min-max band over seeds):"
        f"\n\n{cmp.strip()}\n\nRaw lines: `experiments/results/{STUDY}.tar.gz:NAME/metrics.jsonl`. "
        f"One to three seeds per arm (one seed is an anecdote); within each arm the seeds agree."
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", action="store_true", help="from the study's archive")
    args = ap.parse_args(argv)
    if args.results:
        with results.Studies() as s:
            text = table(s.study(STUDY))
    else:
        runs = ROOT / "runs"
        names = [r for _, _, rs, *_ in ARMS for r in rs]
        dirs = [runs / r for r in names if (runs / r / "metrics.jsonl").exists()]
        results.pack(STUDY, dirs)
        text = table(runs)
    replace_section(LOG, BEGIN, END, text)
    print(json.dumps({"arms": len(ARMS), "log": str(LOG), "figure": str(FIGURE)}))


if __name__ == "__main__":
    main()
