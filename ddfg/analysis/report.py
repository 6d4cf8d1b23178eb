"""The paper's table and figures from run directories (``ddfg report``).

Runs are grouped by algorithm and setting, read from each run's config.yaml: on HO-PP the
setting is ``p=P_r=R`` and the statistic the greedy test return; on the battle envs (SMAX,
SMAC) the setting is ``ENV:MAP`` and the statistic the greedy win rate, against the paper's
SMAC runs of the same map (SMAX is not SMAC: the table says so). Each group's statistic is
the paper's (the mean over seeds of each run's last 5% of evaluations,
``ddfg.analysis.compare``), beside the paper's own runs of the same algorithm and setting at
the same budget (its curves clipped to the group's shortest run). One markdown table per
kind of env, one PNG per setting: our mean and min-max band over seeds (solid), the paper's
(dashed), one colour per algorithm; for DDFG on a battle env also its graph over training
(order shares, entropy), where a learned graph is claimed to matter.
"""

from __future__ import annotations

from dataclasses import dataclass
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
from ddfg.records import read_jsonl

# our algo.name -> the paper's result files' name (the same where absent)
PAPER_NAMES = {"cw_qmix": "cw-qmix", "ow_qmix": "ow-qmix"}
BATTLE_ENVS = ("smax", "smac")
GRAPH_NAMES = {"random": "uniform", "learned": "learned", "full": "full", "none": "no"}


@dataclass(frozen=True)
class Kind:
    """What a table measures: the evaluation key, its threshold, the paper's env name."""

    title: str
    metric: str
    threshold: float
    paper_env: str
    ylabel: str
    digits: int


HOPP = Kind(
    "HO-Predator-Prey", "test_return_mean", 10, "Predator_prey", "mean greedy test return", 1
)
BATTLE = Kind("SMAX", "test_battle_won_mean", 0.5, "smac", "greedy win rate", 2)
BATTLE_NOTE = (
    "SMAX (JaxMARL) is not SMAC: its unit stats, engine and enemy AI differ from StarCraft "
    "II's, so the paper's columns (its SMAC runs of the same map) are a reference, not a "
    "target. Win rate: the share of greedy evaluation episodes won."
)


def kind_of(setting: str) -> Kind:
    return BATTLE if setting.split(":")[0] in BATTLE_ENVS else HOPP


def _num(x: float) -> str:
    return f"{x:g}" if x != 0 else "0"


def run_key(run_dir: str | Path) -> tuple[str, str]:
    """(setting, algorithm) of a run directory: ``("p=-1_r=0", "ddfg")`` on HO-PP,
    ``("smax:3s5z", "ddfg (learned graph)")`` on a battle env (DDFG's arms by their graph
    policy). ValueError for a directory without config.yaml or a run of another env."""
    path = Path(run_dir) / "config.yaml"
    if not path.exists():
        raise ValueError(f"{run_dir}: no config.yaml (not a run directory)")
    cfg = yaml.safe_load(path.read_text()) or {}
    env, algo = cfg.get("env") or {}, cfg.get("algo") or {}
    name = str(algo["name"])
    if env.get("name") in BATTLE_ENVS:
        if name == "ddfg":
            graph = str(algo.get("graph_policy", "random"))
            name = f"ddfg ({GRAPH_NAMES.get(graph, graph)} graph)"
        map_name = (env.get("kwargs") or {}).get("map_name", "3s5z")
        return f"{env['name']}:{map_name}", name
    if env.get("name") != "hopp":
        raise ValueError(
            f"{run_dir}: env.name={env.get('name')!r}; the report covers hopp, smax and smac runs"
        )
    setting = f"p={_num(float(env['penalty']))}_r={_num(float(env['time_penalty']))}"
    return setting + _rules(env), name


def _rules(env: dict) -> str:
    """The setting's suffix for HO-PP's catch rules: none for the paper's stated ones (catch
    from the 8 neighbouring cells, occupied cells masked: the env's defaults),
    ``_codes-rules`` for those of the code behind its curves, else both settings named."""
    n = int(env.get("catch_neighbourhood", 8))
    masked = bool(env.get("mask_occupied", True))
    if (n, masked) == (8, True):
        return ""
    if (n, masked) == (4, False):
        return "_codes-rules"
    return f"_catch{n}_{'masked' if masked else 'unmasked'}"


def _paper_setting(setting: str) -> str:
    """The paper's name of a setting: a battle env's map; HO-PP's ``p=P_r=R`` (the paper's
    runs are one set whatever rules ours ran under)."""
    if ":" in setting:
        return setting.split(":", 1)[1]
    return "_".join(setting.split("_")[:2])


def _paper_algo(label: str) -> str:
    base = label.split(" (")[0]
    return PAPER_NAMES.get(base, base)


def _stat(row: dict, digits: int = 1) -> str:
    if not row["seeds"]:
        return "-"
    if row["seeds"] == 1:  # no spread to give: one seed
        return f"{row['last5_mean']:.{digits}f}"
    return f"{row['last5_mean']:.{digits}f} ± {row['last5_std']:.{digits}f}"


def _first(curves: dict[str, Curve], t: float) -> str:
    return ", ".join(_k(first_above(c, t)) for c in curves.values()) or "-"


def report(
    run_dirs: list[str | Path],
    out_dir: str | Path,
    *,
    max_steps: int | None = None,
    path: str | Path = PAPER_CURVES,
    labels: dict[str, str] | None = None,
) -> str:
    """Write ``report.md`` and ``report_<setting>.png`` into ``out_dir`` (a battle setting's
    ``:`` as ``_``; DDFG's graph on a battle map in ``report_<setting>_graph.png``); returns
    the markdown. ``max_steps``: clip every curve there (default: each group's shortest
    run). ``labels``: run dir -> its arm's name in place of the algorithm (runs of one
    algorithm under two configs, e.g. ``"ddfg (recipe)"``); the paper's runs beside it are
    those of the name before `` (``."""
    labels = {str(Path(k)): v for k, v in (labels or {}).items()}
    groups: dict[tuple[str, str], list[Path]] = {}
    for d in run_dirs:
        setting, algo = run_key(d)
        groups.setdefault((setting, labels.get(str(Path(d)), algo)), []).append(Path(d))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tables = []
    for kind in (HOPP, BATTLE):
        settings = sorted({s for s, _ in groups if kind_of(s) is kind})
        if settings:
            tables.append(_table(kind, settings, groups, out_dir, max_steps, path))
    md = "\n\n".join(tables) + "\n"
    (out_dir / "report.md").write_text(md)
    return md


def _table(kind: Kind, settings, groups, out_dir: Path, max_steps, path) -> str:
    t, dg = kind.threshold, kind.digits
    battle = kind is BATTLE
    lines = [f"{BATTLE_NOTE}\n"] if battle else []
    lines += [
        f"| {'map' if battle else 'setting'} | algorithm | our seeds | budget | ours: last 5% | "
        f"paper{' (SMAC)' if battle else ''}: last 5% (same budget) | paper seeds | "
        f"ours: first > {t:g} | paper: first > {t:g} |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    graphs = []
    for setting in settings:
        series = []
        for s, algo in sorted(k for k in groups if k[0] == setting):
            ours = {str(d): clip(run_curve(d, kind.metric), max_steps) for d in groups[(s, algo)]}
            budget = max_steps or min((c[-1][0] for c in ours.values() if c), default=0)
            ours = {d: clip(c, budget) for d, c in ours.items()}  # every seed: one budget
            try:
                paper = load_paper(
                    _paper_setting(setting), _paper_algo(algo), env=kind.paper_env, path=path
                )
                paper = {k: clip(c, budget) for k, c in paper.items()}
            except ValueError:  # the paper has no such runs (e.g. an algorithm it lacks)
                paper = {}
            mine, theirs = summary_row(algo, ours), summary_row(algo, paper)
            lines.append(
                f"| {_paper_setting(setting) if battle else setting} | {algo} | {mine['seeds']} | "
                f"{budget / 1000:.0f}k | {_stat(mine, dg)} | {_stat(theirs, dg)} | "
                f"{theirs['seeds'] or '-'} | {_first(ours, t)} | {_first(paper, t)} |"
            )
            series.append((algo, ours, paper))
            if battle and algo.startswith("ddfg"):
                graphs.append((setting, algo, groups[(s, algo)], budget))
        name = setting.replace(":", "_")
        title = f"{kind.title} {_paper_setting(setting) if battle else setting}"
        _figure(series, title, kind.ylabel, out_dir / f"report_{name}.png")
    if graphs:
        lines += ["", graph_table(graphs)]
        for setting in sorted({g[0] for g in graphs}):
            mine = [g for g in graphs if g[0] == setting]
            _graph_figure(mine, setting, out_dir / f"report_{setting.replace(':', '_')}_graph.png")
    return "\n".join(lines)


GRAPH_KEYS = (
    "factor_order_1",
    "factor_order_2",
    "factor_order_3",
    "graph_entropy",
    "graph_ratio_dev",
)


def graph_series(run_dir: str | Path, budget: int | None = None) -> dict[str, Curve]:
    """{key: [(env_steps, value)]} of the sampled training graphs' order shares and the graph
    policy's entropy, from the training lines of a run's metrics.jsonl."""
    out: dict[str, Curve] = {k: [] for k in GRAPH_KEYS}
    for rec in read_jsonl(Path(run_dir) / "metrics.jsonl"):
        if budget is not None and rec.get("env_steps", 0) > budget:
            break
        for k in GRAPH_KEYS:
            if rec.get(k) is not None:
                out[k].append((rec["env_steps"], float(rec[k])))
    return out


def graph_table(graphs) -> str:
    """Markdown: for each DDFG arm (seeds averaged) its graph at a tenth, half and the end
    of its budget: the share of factors of each order, the graph policy's entropy and how
    far its PPO update moves it."""
    lines = [
        "DDFG's sampled graphs over training: the share of the sampled factors by order; the "
        "graph policy's entropy over the agents alive, averaged over its factors (a uniform "
        "graph's is ln of the number alive, so it rises as fewer allies die); the mean "
        "|ratio - 1| of its PPO update (`graph_ratio_dev`: 0 for a graph that never moves).",
        "",
        "| map | arm | env steps | order 1 | order 2 | order 3 | entropy | ratio dev |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for setting, algo, dirs, budget in graphs:
        runs = [graph_series(d, budget) for d in dirs]
        for share in (0.1, 0.5, 1.0):
            at = int(budget * share)
            vals = []
            for k in GRAPH_KEYS:
                got = [_at(r[k], at) for r in runs]
                got = [v for v in got if v is not None]
                fmt = ".1e" if k == "graph_ratio_dev" else ".3f"
                vals.append(f"{sum(got) / len(got):{fmt}}" if got else "-")
            lines.append(
                f"| {_paper_setting(setting)} | {algo} | {at / 1000:.0f}k | "
                + " | ".join(vals)
                + " |"
            )
    return "\n".join(lines)


def _at(curve: Curve, step: int) -> float | None:
    """The value of the last point at or before ``step`` (None: none yet)."""
    got = None
    for s, v in curve:
        if s > step:
            break
        got = v
    return got


def _graph_figure(graphs, setting: str, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for i, (_, algo, dirs, budget) in enumerate(graphs):
        for d in dirs:
            g = graph_series(d, budget)
            for j, k in enumerate(GRAPH_KEYS[:3]):
                if g[k] and any(v > 0 for _, v in g[k]):
                    x, y = zip(*g[k])
                    ax1.plot(x, y, ["-", "--", ":"][j], color=f"C{i}", lw=1, label=f"{algo} {k}")
            if g["graph_entropy"]:
                x, y = zip(*g["graph_entropy"])
                ax2.plot(x, y, color=f"C{i}", lw=1, label=algo)
    ax1.set_ylabel("share of the sampled factors")
    ax2.set_ylabel("graph policy entropy (per factor)")
    for ax in (ax1, ax2):
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:  # a run without graph lines draws nothing
            ax.legend(fontsize=7)
    fig.suptitle(f"DDFG's graph on {_paper_setting(setting)} ({setting.split(':')[0]})")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def _figure(series, title: str, ylabel: str, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    # the paper's runs of one algorithm once (DDFG's arms share them), clipped to the
    # longest budget among the arms that share them
    reach = [max((c[-1][0] for c in paper.values() if c), default=-1) for *_, paper in series]
    longest: dict[str, int] = {}  # the paper's algorithm -> the series that draws its runs
    for i, (algo, _, _) in enumerate(series):
        k = _paper_algo(algo)
        if k not in longest or reach[i] > reach[longest[k]]:
            longest[k] = i
    for i, (algo, ours, paper) in enumerate(series):
        theirs = _paper_algo(algo)
        for curves, style, who in ((ours, "-", "ours"), (paper, "--", "paper")):
            x, mean, lo, hi = _band([c for c in curves.values() if c])
            if not x or (who == "paper" and longest[theirs] != i):
                continue
            label = f"{algo} ours" if who == "ours" else f"{theirs} paper"
            ax.plot(x, mean, style, color=f"C{i}", lw=1.2, label=f"{label} (n={len(curves)})")
            ax.fill_between(x, lo, hi, color=f"C{i}", alpha=0.12 if who == "ours" else 0.06, lw=0)
    ax.set_xlabel("env steps")
    ax.set_ylabel(f"{ylabel} (min-max over seeds)")
    ax.set_title(f"{title}: ours (solid) and the paper's (dashed)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


__all__ = ["PAPER_NAMES", "graph_series", "report", "run_key"]
