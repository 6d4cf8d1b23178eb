"""Our runs against the paper's own evaluation curves (``ddfg compare``).

The paper's curves are every evaluation of every run behind its figures
(``data/paper_eval_curves.csv.gz``: env, setting, algo, seed, env_steps, value). The
paper's statistic is the mean of a run's last 5% of evaluations, averaged over seeds; the
plateau exit of a run is the first env step whose test return passes 10 / 30 / 40. Series
that are exact copies (the released p=-1 DDFG files hold seeds 1 and 2 twice) count once.
"""

from __future__ import annotations

import csv
import functools
import gzip
import math
from importlib.resources import files
from pathlib import Path

# every evaluation behind the paper's figures (its result files), shipped as package data
PAPER_CURVES = Path(str(files("ddfg") / "data" / "paper_eval_curves.csv.gz"))
THRESHOLDS = (10, 30, 40)

Curve = list[tuple[int, float]]  # (env_steps, test return), ascending steps


def load_paper(
    setting: str, algo: str = "ddfg", env: str = "Predator_prey", path: str | Path = PAPER_CURVES
) -> dict[str, Curve]:
    """The paper's runs of ``algo`` at ``setting`` (e.g. ``p=-1_r=0``), one curve per
    distinct seed: {seed: [(env_steps, value), ...]}. Raises ValueError naming the
    settings and algorithms there are when nothing matches."""
    if not Path(path).exists():
        raise ValueError(
            f"the paper's curves are not at {path} (a checkout has them in "
            "data/; elsewhere pass --curves FILE)"
        )
    stat = Path(path).stat()
    index = _paper_index(str(Path(path).resolve()), stat.st_mtime_ns, stat.st_size)
    settings = index.get(env, {})
    if setting not in settings:
        raise ValueError(
            f"no paper setting {setting!r} for {env} (there are: {', '.join(sorted(settings))})"
        )
    if algo not in settings[setting]:
        raise ValueError(
            f"no paper runs of {algo!r} at {setting} (there are: "
            f"{', '.join(sorted(settings[setting]))})"
        )
    return {seed: list(curve) for seed, curve in settings[setting][algo].items()}


@functools.lru_cache(maxsize=4)
def _paper_index(path: str, mtime_ns: int, size: int) -> dict[str, dict[str, dict[str, dict]]]:
    """Every run in the curves file, read once per file version (a report asks for dozens
    of settings and algorithms; the file has 359k rows): {env: {setting: {algo: {seed:
    curve}}}}, each algorithm's seeds with exact copies dropped. ``mtime_ns`` and ``size``
    are the cache key: a rewritten file is read again."""
    rows: dict[str, dict[str, dict[str, dict[str, Curve]]]] = {}
    with gzip.open(path, "rt", newline="") as f:
        reader = csv.reader(f)
        col = {name: i for i, name in enumerate(next(reader))}
        e, st, a, sd, x, v = (
            col[k] for k in ("env", "setting", "algo", "seed", "env_steps", "value")
        )
        for row in reader:
            runs = rows.setdefault(row[e], {}).setdefault(row[st], {}).setdefault(row[a], {})
            runs.setdefault(row[sd], []).append((int(row[x]), float(row[v])))
    for settings in rows.values():
        for algos in settings.values():
            for algo, runs in algos.items():
                algos[algo] = _distinct(runs)
    return rows


def _distinct(runs: dict[str, Curve]) -> dict[str, Curve]:
    """The runs sorted by step, a seed that copies an earlier one dropped."""
    distinct: dict[str, Curve] = {}
    for seed in sorted(runs, key=lambda s: (len(s), s)):
        curve = sorted(runs[seed])
        if not any(_copies(curve, c) for c in distinct.values()):
            distinct[seed] = curve
    return distinct


def _copies(a: Curve, b: Curve) -> bool:
    """The same run filed twice: equal on at least 95% of the shorter curve's points (the
    copies in the released files part only in a few evaluations past 2M)."""
    n = min(len(a), len(b))
    return n > 0 and sum(x == y for x, y in zip(a, b)) >= 0.95 * n


def last_share_mean(curve: Curve, share: float = 0.05) -> float:
    """The paper's statistic: the mean of the last ``share`` of a run's evaluations."""
    if not curve:
        return math.nan
    n = max(1, round(share * len(curve)))
    return sum(v for _, v in curve[-n:]) / n


def first_above(curve: Curve, threshold: float) -> int | None:
    """The first env step with a test return above ``threshold`` (None: never)."""
    return next((s for s, v in curve if v > threshold), None)


def run_curve(run_dir: str | Path, metric: str = "test_return_mean") -> Curve:
    """[(env_steps, metric)] of a run's evaluations (default: the greedy test return)."""
    from ddfg.analysis.plot import eval_points

    # a clear error for `ddfg compare` / `ddfg report` and the API alike, not a traceback
    if not (Path(run_dir) / "metrics.jsonl").is_file():
        raise ValueError(f"{run_dir}: no metrics.jsonl (not a run directory)")
    steps, _, rets = eval_points(run_dir, metric)
    return list(zip(steps, rets))


def clip(curve: Curve, max_steps: int | None) -> Curve:
    return curve if max_steps is None else [(s, v) for s, v in curve if s <= max_steps]


def summary_row(name: str, curves: dict[str, Curve]) -> dict:
    stats = [last_share_mean(c) for c in curves.values()]
    mean = sum(stats) / len(stats) if stats else math.nan
    std = math.sqrt(sum((x - mean) ** 2 for x in stats) / len(stats)) if stats else math.nan
    return {
        "name": name,
        "seeds": len(curves),
        "last5_mean": mean,
        "last5_std": std,
        "last5": stats,
        "steps": max((c[-1][0] for c in curves.values() if c), default=0),
        **{f"first>{t}": [first_above(c, t) for c in curves.values()] for t in THRESHOLDS},
    }


def _k(x: int | None) -> str:
    return "never" if x is None else f"{x / 1000:.0f}k"


def table(rows: list[dict]) -> str:
    head = (
        "| runs | seeds | budget | last 5% (mean ± std over seeds) | per seed | "
        "first > 10 | first > 30 | first > 40 |\n|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        per = ", ".join(f"{x:.1f}" for x in r["last5"])
        firsts = [", ".join(_k(x) for x in r[f"first>{t}"]) for t in THRESHOLDS]
        lines.append(
            f"| {r['name']} | {r['seeds']} | {r['steps'] / 1000:.0f}k | "
            f"{r['last5_mean']:.1f} ± {r['last5_std']:.1f} | {per} | " + " | ".join(firsts) + " |"
        )
    return "\n".join(lines)


def _band(curves: list[Curve]):
    """Mean, min and max over curves at the env steps all of them reach (nearest <= s)."""
    if not curves:
        return [], [], [], []
    grid = sorted({s for s, _ in curves[0]})
    end = min(c[-1][0] for c in curves)
    grid = [s for s in grid if s <= end]
    cols = []
    for c in curves:
        vals, j = [], 0
        for s in grid:
            while j + 1 < len(c) and c[j + 1][0] <= s:
                j += 1
            vals.append(c[j][1])
        cols.append(vals)
    rows = list(zip(*cols))
    return (grid, [sum(r) / len(r) for r in rows], [min(r) for r in rows], [max(r) for r in rows])


def compare(
    groups: dict[str, list[str | Path]],
    setting: str,
    out: str | Path | None = None,
    algo: str = "ddfg",
    max_steps: int | None = None,
    path: str | Path = PAPER_CURVES,
) -> str:
    """Markdown table (and, with ``out``, a PNG) of our run groups {label: run dirs} beside
    the paper's ``algo`` at ``setting``, each clipped to ``max_steps`` when given (the
    statistic is then over the clipped curves: the same budget for both)."""
    paper = {s: clip(c, max_steps) for s, c in load_paper(setting, algo, path=path).items()}
    rows = [summary_row(f"paper {algo} {setting}", paper)]
    ours = {}
    for label, dirs in groups.items():
        ours[label] = {str(d): clip(run_curve(d), max_steps) for d in dirs}
        rows.append(summary_row(label, ours[label]))
    if out is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(8, 4.5))
        for i, (label, curves) in enumerate([(f"paper {algo}", paper), *ours.items()]):
            x, mean, lo, hi = _band(list(curves.values()))
            color = "black" if i == 0 else f"C{i - 1}"
            ax.plot(x, mean, color=color, label=f"{label} (n={len(curves)})", lw=1.2)
            ax.fill_between(x, lo, hi, color=color, alpha=0.15, lw=0)
        ax.set_xlabel("env steps")
        ax.set_ylabel("mean greedy test return (min-max over seeds)")
        ax.set_title(f"HO-Predator-Prey {setting}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=100)
        plt.close(fig)
    return table(rows)
