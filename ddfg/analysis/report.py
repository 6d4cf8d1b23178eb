"""The paper's table and figures from run directories (``ddfg report``).

Runs are grouped by algorithm and HO-PP setting (``p=P_r=R``, from each run's
config.yaml); each group's statistic is the paper's (the mean over seeds of each run's last
5% of evaluations, ``ddfg.analysis.compare``), beside the paper's own runs of the same algorithm and
setting at the same budget (its curves clipped to the group's shortest run). One markdown
table for all settings and one PNG per setting: our mean and min-max band over seeds
(solid), the paper's (dashed), one colour per algorithm.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from ddfg.analysis.compare import (
    PAPER_CURVES,
    Curve,
    _band,
    _k,
    clip,
    first_above,
    load_paper,
    run_curve,
    summary_row,
)

# our algo.name -> the paper's result files' name (the same where absent)
PAPER_NAMES = {"cw_qmix": "cw-qmix", "ow_qmix": "ow-qmix"}


def _num(x: float) -> str:
    return f"{x:g}" if x != 0 else "0"


def run_key(run_dir: str | Path) -> tuple[str, str]:
    """(setting, algo.name) of a run directory: ``("p=-1_r=0", "ddfg")``. ValueError for
    a directory without config.yaml or a run that is not HO-PP."""
    path = Path(run_dir) / "config.yaml"
    if not path.exists():
        raise ValueError(f"{run_dir}: no config.yaml (not a run directory)")
    cfg = yaml.safe_load(path.read_text()) or {}
    env, algo = cfg.get("env") or {}, cfg.get("algo") or {}
    if env.get("name") != "hopp":
        raise ValueError(f"{run_dir}: env.name={env.get('name')!r}; the report covers hopp runs")
    setting = f"p={_num(float(env['penalty']))}_r={_num(float(env['time_penalty']))}"
    return setting, str(algo["name"])


def _stat(row: dict) -> str:
    if not row["seeds"]:
        return "-"
    return f"{row['last5_mean']:.1f} ± {row['last5_std']:.1f}"


def _first(curves: dict[str, Curve], t: float) -> str:
    return ", ".join(_k(first_above(c, t)) for c in curves.values()) or "-"


def report(
    run_dirs: list[str | Path],
    out_dir: str | Path,
    *,
    max_steps: int | None = None,
    path: str | Path = PAPER_CURVES,
) -> str:
    """Write ``report.md`` and ``report_<setting>.png`` into ``out_dir``; returns the
    markdown. ``max_steps``: clip every curve there (default: each group's shortest run)."""
    groups: dict[tuple[str, str], list[Path]] = {}
    for d in run_dirs:
        groups.setdefault(run_key(d), []).append(Path(d))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    lines = [
        "| setting | algorithm | our seeds | budget | ours: last 5% | paper: last 5% "
        "(same budget) | paper seeds | ours: first > 10 | paper: first > 10 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for setting in sorted({s for s, _ in groups}):
        series = []
        for s, algo in sorted(k for k in groups if k[0] == setting):
            ours = {str(d): clip(run_curve(d), max_steps) for d in groups[(s, algo)]}
            budget = max_steps or min((c[-1][0] for c in ours.values() if c), default=0)
            ours = {d: clip(c, budget) for d, c in ours.items()}  # every seed: one budget
            try:
                paper = load_paper(setting, PAPER_NAMES.get(algo, algo), path=path)
                paper = {k: clip(c, budget) for k, c in paper.items()}
            except ValueError:  # the paper has no such runs (e.g. an algorithm it lacks)
                paper = {}
            mine, theirs = summary_row(algo, ours), summary_row(algo, paper)
            lines.append(
                f"| {setting} | {algo} | {mine['seeds']} | {budget / 1000:.0f}k | "
                f"{_stat(mine)} | {_stat(theirs)} | {theirs['seeds'] or '-'} | "
                f"{_first(ours, 10)} | {_first(paper, 10)} |"
            )
            series.append((algo, ours, paper))
        _figure(series, setting, out_dir / f"report_{setting}.png")
    md = "\n".join(lines) + "\n"
    (out_dir / "report.md").write_text(md)
    return md


def _figure(series, setting: str, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i, (algo, ours, paper) in enumerate(series):
        for curves, style, who in ((ours, "-", "ours"), (paper, "--", "paper")):
            x, mean, lo, hi = _band([c for c in curves.values() if c])
            if not x:
                continue
            ax.plot(x, mean, style, color=f"C{i}", lw=1.2, label=f"{algo} {who} (n={len(curves)})")
            ax.fill_between(x, lo, hi, color=f"C{i}", alpha=0.12 if who == "ours" else 0.06, lw=0)
    ax.set_xlabel("env steps")
    ax.set_ylabel("mean greedy test return (min-max over seeds)")
    ax.set_title(f"HO-Predator-Prey {setting}: ours (solid) and the paper's (dashed)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


__all__ = ["PAPER_NAMES", "report", "run_key"]
