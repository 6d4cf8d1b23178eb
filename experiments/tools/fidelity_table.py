"""The arms table of docs/fidelity.md from run directories (and their metrics, copied to
docs/fidelity/ so the figures survive the run dirs), plus the curves over the paper's.

    python scripts/fidelity_table.py
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
sys.path.insert(0, str(ROOT))

from arm_stats import stats  # noqa: E402
from doc_sections import replace_section  # noqa: E402

# (label, what it sets over the default, run dirs under runs/)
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
    ),
]


def k(x):
    return "never" if x is None else f"{x / 1000:.0f}k"


def main() -> None:
    out = ROOT / "docs" / "fidelity"
    out.mkdir(parents=True, exist_ok=True)
    rows = [
        "| arm | settings | seeds | budget | first > 10 | first > 30 | mean 250k-300k | "
        "best | evaluations at exactly 0, 50k-300k |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    groups = []
    for label, what, runs in ARMS:
        dirs = [ROOT / "runs" / r for r in runs if (ROOT / "runs" / r / "metrics.jsonl").exists()]
        for d in dirs:
            shutil.copy(d / "metrics.jsonl", out / f"{d.name}_metrics.jsonl")
        st = [stats(d) for d in dirs]
        seeds = ", ".join(d.name.rsplit("-s", 1)[1] for d in dirs)
        rows.append(
            f"| {label} | {what} | {seeds} | {', '.join(k(s['steps']) for s in st)} | "
            f"{', '.join(k(s['first>10']) for s in st)} | "
            f"{', '.join(k(s['first>30']) for s in st)} | "
            f"{', '.join(str(s['mean250-300k']) for s in st)} | "
            f"{', '.join(str(s['best']) for s in st)} | "
            f"{', '.join(str(s['zero_share_50-300k']) for s in st)} |"
        )
        groups.append(f"{label}=" + ",".join(str(out / f"{d.name}_metrics.jsonl") for d in dirs))
    table = "\n".join(rows)
    cmd = [
        sys.executable,
        "-m",
        "launch.cli",
        "compare",
        "--paper",
        "p=-1_r=0",
        "--max-steps",
        "300000",
        "--out",
        str(ROOT / "docs" / "fidelity_p-1_300k.png"),
    ]
    for label, _, runs in ARMS:
        dirs = [str(ROOT / "runs" / r) for r in runs if (ROOT / "runs" / r).exists()]
        if dirs:
            cmd += ["--group", f"{label}={','.join(dirs)}"]
    cmp = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True).stdout
    text = (
        f"{table}\n\nThe paper's statistic at the same budget (`ddfg compare --paper "
        f"p=-1_r=0 --max-steps 300000 --group ...`; `docs/fidelity_p-1_300k.png`: mean "
        f"and min-max band over seeds):\n\n{cmp.strip()}\n\nRaw lines: "
        f"`docs/fidelity/NAME_metrics.jsonl`. One to three seeds per arm (one seed is an "
        f"anecdote); within each arm the seeds agree."
    )
    replace_section(
        ROOT / "docs" / "fidelity.md", "<!-- arms-table -->", "<!-- /arms-table -->", text
    )
    print(json.dumps({"arms": len(ARMS)}))


if __name__ == "__main__":
    main()
