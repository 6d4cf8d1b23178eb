"""docs/results.md from the committed results: one table of every documented result.

Each row names runs inside the archives of experiments/results/ (``STUDY/NAME``), the
budget they are read to, and the paper's runs to set beside them (setting and algorithm,
clipped to the same budget). The statistic is the paper's: each run's mean greedy test
return over its last 5% of evaluations, mean ± std over seeds; "first > 10" is each
seed's first evaluation above 10.

    python -m experiments.tools.results_doc            # writes docs/results.md
    python -m experiments.tools.results_doc --check    # exit 1 when docs/results.md is stale
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tarfile
import tempfile
from dataclasses import dataclass
from pathlib import Path

import yaml

from ddfg.analysis.compare import clip, first_above, last_share_mean, load_paper, run_curve
from ddfg.analysis.report import report

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "experiments" / "results"
OUT = ROOT / "docs" / "results.md"
FIGURES = ROOT / "docs" / "figures"
STATED, CODES = "stated", "the code's"


@dataclass(frozen=True)
class Row:
    what: str
    rules: str
    runs: tuple[str, ...]  # STUDY/NAME (or STUDY/sub/NAME) inside experiments/results
    budget: int
    paper: tuple[str, str] | None  # (setting, algo) of the paper's runs, or none
    command: str
    note: str = ""


_CR = "env.catch_neighbourhood=4 env.mask_occupied=false"
# the default DDFG until 2026-12-24 (CP rank 1, the optimistic loss annealed to the MSE over
# 300k-1M, epsilon only, replay 5000, 4 updates per 4 episodes): its runs' settings
OLD = "--config experiments/configs/rank1-optimistic.yaml"
OLD_NAME = "DDFG, rank 1 + optimistic loss (the default until 2026-12-24)"
_U8 = ("cp-rank/st-r2u8-s0", "cp-rank/st-r2u8-s1")
_DEFAULT_NOTE = "the config was chosen on seeds 0, 1 (experiments/log.md §13)"
# the default since 2026-12-25: the same training, evaluation on 84 factors (log §18)
_DENSE = ("dense-eval/evd-s7", "dense-eval/evd-s8")
_E25 = "eval.factor_fraction=null"  # the runs before 2026-12-25: evaluation on training's 25
_U8_NAME = "DDFG, default training, evaluated on 25 factors"


def _seeds(run: str, *ks: int) -> tuple[str, ...]:
    """STUDY/NAME-sK for each seed K."""
    return tuple(f"{run}-s{k}" for k in ks)


# runs a row or arm names that are still going (issue 34 item 3): shown once packed
PENDING: frozenset[str] = frozenset()
ROWS = (
    *(
        Row("DDFG, default config, p = -1", STATED, _DENSE, budget, ("p=-1_r=0", "ddfg"),
            "ddfg train run.seed=K run.total_env_steps=1000000",
            "seeds 7, 8: no run used them (experiments/log.md §18)")
        for budget in (500_000, 1_000_000)
    ),
    *(
        Row(f"{_U8_NAME}, p = -1", STATED, _U8, budget, ("p=-1_r=0", "ddfg"),
            f"ddfg train {_E25} run.seed=K", _DEFAULT_NOTE)
        for budget in (500_000, 1_000_000, 2_000_000)
    ),
    Row(f"{_U8_NAME}, p = -1", CODES, ("cp-rank/cr-u8-s5", "cp-rank/cr-u8-s6"),
        2_000_000, ("p=-1_r=0", "ddfg"), f"ddfg train {_CR} {_E25} run.seed=K",
        "seeds 5, 6: no run on these rules used them"),
    Row(f"{OLD_NAME}, p = -1", STATED,
        tuple(f"default-2m/ann-s{k}" for k in range(4)), 2_000_000, ("p=-1_r=0", "ddfg"),
        f"ddfg train {OLD} run.seed=K", "seeds 0-2 fixed the schedule; seed 3 unseen"),
    Row(f"{OLD_NAME}, p = -1.5", STATED,
        ("default-2m/ann-p15-s1", "default-2m/ann-p15-s2"), 2_000_000, ("p=-1.5_r=0", "ddfg"),
        f"ddfg train {OLD} env.penalty=-1.5 run.seed=K"),
    Row(f"{OLD_NAME}, p = -0.5", STATED, ("default-2m/dp05-s2",), 200_000,
        ("p=-0.5_r=0", "ddfg"), f"ddfg train {OLD} env.penalty=-0.5 run.seed=2"),
    Row(f"{OLD_NAME}, p = 0", STATED, ("default-2m/dp0-s2",), 200_000,
        ("p=0_r=0", "ddfg"), f"ddfg train {OLD} env.penalty=0 run.seed=2"),
    Row("DDFG, the codes-rules recipe at CP rank 1 (its first version), p = -1", CODES,
        ("codes-rules/p700-4-s0", "codes-rules/p700-4-s1", "codes-rules/cr-s2"), 2_000_000,
        ("p=-1_r=0", "ddfg"),
        "ddfg train --config deploy/configs/recipes/codes-rules.yaml run.seed=K "
        "algo.cp_rank=1 algo.td_over_weight=0.1 algo.td_over_weight_finish=1 "
        "algo.td_over_anneal_start=300000 algo.td_over_anneal_steps=200000",
        "seeds 0, 1 branched at 700k from the runs the recipe was found on; seed 2 from scratch"),
    Row("DDFG, `recipes/codes-rules.yaml` (CP rank 2), p = -1", CODES,
        ("cp-rank/cand-cr-s3", "cp-rank/cand-cr-s4"), 1_000_000, ("p=-1_r=0", "ddfg"),
        "ddfg train --config deploy/configs/recipes/codes-rules.yaml run.seed=K",
        "seeds 3, 4: no run on these rules used them (experiments/log.md §11)"),
    Row("DDFG, `recipes/codes-rules.yaml` (CP rank 2), p = -1, to 2M", CODES,
        ("cp-rank/cand-cr-s3", "cp-rank/cand-cr-s4"), 2_000_000, ("p=-1_r=0", "ddfg"),
        "ddfg train --config deploy/configs/recipes/codes-rules.yaml run.seed=K",
        "seeds 3, 4: no run on these rules used them"),
    Row("DDFG, `recipes/codes-rules.yaml` on the stated rules, p = -1", STATED,
        ("cp-rank/st-rec-s0",), 1_000_000, ("p=-1_r=0", "ddfg"),
        "ddfg train --config deploy/configs/recipes/codes-rules.yaml "
        "env.catch_neighbourhood=8 env.mask_occupied=true run.seed=0",
        "one seed; 49.4 at 500k; falls from 50 to 45 when its late phase starts at 700k"),
    Row(f"{OLD_NAME}, p = -1", CODES, ("codes-rules/ddfg4-s0",), 500_000,
        ("p=-1_r=0", "ddfg"), f"ddfg train {OLD} {_CR}", "stays on the never-catch plateau"),
    Row("DDFG, learned graph (`recipes/learned-graph.yaml`: 6 factors, positions)", STATED,
        tuple(f"sparse-graphs/lpm6-s{k}" for k in range(1, 5)), 1_000_000, ("p=-1_r=0", "ddfg"),
        "ddfg train --config deploy/configs/recipes/learned-graph.yaml run.seed=K",
        "the paper's runs: 25 factors"),
    Row("DDFG, uniform graph, 6 factors (its control)", STATED,
        tuple(f"sparse-graphs/udis6-s{k}" for k in range(1, 5)), 1_000_000, ("p=-1_r=0", "ddfg"),
        f"ddfg train {OLD} algo.n_factors=6 algo.graph_draws=distinct run.seed=K"),
    *(
        Row(f"{name}, p = -1", STATED,
            (f"report-small/hopp-small/{algo}-s0", f"report-small/hopp-small/{algo}-s1"),
            500_000, ("p=-1_r=0", algo.replace("_", "-")),
            "ddfg sweep --config deploy/configs/sweeps/hopp-small.yaml",
            "its ddfg arm ran the default until 2026-12-24" if algo == "ddfg" else "")
        for algo, name in (("ddfg", "DDFG (grid)"), ("dcg", "DCG"), ("sopcg", "SOPCG"),
                           ("cw_qmix", "CW-QMIX"), ("vdn", "VDN"), ("qmix", "QMIX"),
                           ("rmappo", "RMAPPO"))
    ),
    Row("DDFG, CP rank 2, plain MSE, p = -1", STATED, ("cp-rank/r2mse-s0", "cp-rank/r2mse-s1"),
        500_000, ("p=-1_r=0", "ddfg"),
        f"ddfg train {OLD} algo.cp_rank=2 algo.td_over_weight=1 algo.td_over_weight_finish=null "
        "run.seed=K", "experiments/log.md §11, §12"),
    Row("DDFG, CP rank 2, plain MSE, p = -1, to 1M", STATED,
        ("cp-rank/r2mse-s0", "cp-rank/r2mse-s1"), 1_000_000, ("p=-1_r=0", "ddfg"),
        f"ddfg train {OLD} algo.cp_rank=2 algo.td_over_weight=1 algo.td_over_weight_finish=null "
        "run.seed=K", "experiments/log.md §12"),
    Row("DDFG, CP rank 2, plain MSE, DCG's replay of 500 episodes, p = -1", STATED,
        ("cp-rank/st-r2r500-s0", "cp-rank/st-r2r500-s1"), 500_000, ("p=-1_r=0", "ddfg"),
        "ddfg train --config experiments/configs/rank2-stated.yaml run.seed=K",
        "seed 1 never leaves the plateau (to 746k); seed 0: 56.0 at 1M"),
    Row("DCG, p = -1, to 1M", STATED, ("stated-1m/dcg-1m-s0", "stated-1m/dcg-1m-s1"),
        1_000_000, ("p=-1_r=0", "dcg"),
        "ddfg train algo.name=dcg run.seed=K run.total_env_steps=1000000",
        "seed 0 resumed at 500k (the shipped model's run); seed 1 from scratch (code of "
        "50e965b) never leaves the plateau, where the grid's seed 1 (code of 2026-12-20) "
        "did by 500k"),
    *(
        Row(f"{name}, p = -1, to 1M", STATED, _seeds(f"stated-1m/{algo}-1m", 0, 1), 1_000_000,
            ("p=-1_r=0", algo.replace("_", "-")),
            f"ddfg train algo.name={algo} run.seed=K run.total_env_steps=1000000",
            "from scratch (code of 50e965b; the grid's 500k runs kept no replay)")
        for algo, name in (("sopcg", "SOPCG"), ("cw_qmix", "CW-QMIX"), ("vdn", "VDN"))
    ),
    *(
        Row(f"{name}, p = -1", CODES,
            tuple(f"codes-rules-baselines/cr-{algo}-s{k}" for k in range(seeds)), budget,
            ("p=-1_r=0", algo.replace("_", "-")), f"ddfg train algo.name={algo} {_CR}",
            "one seed: an anecdote" if seeds == 1 else "")
        # issue 34: 2 seeds to 1M where the paper's leave the plateau, 1 seed to 500k elsewhere
        for algo, name, budget, seeds in (
            ("dcg", "DCG", 1_000_000, 2), ("sopcg", "SOPCG", 1_000_000, 2),
            ("ow_qmix", "OW-QMIX", 1_000_000, 2), ("casec", "CASEC", 1_000_000, 2),
            ("vdn", "VDN", 500_000, 1), ("qmix", "QMIX", 500_000, 1),
            ("cw_qmix", "CW-QMIX", 500_000, 1), ("qtran", "QTRAN", 500_000, 1),
            ("qplex", "QPLEX", 500_000, 1), ("rmappo", "RMAPPO", 500_000, 1))
    ),
    *(
        Row(f"DDFG on {env} (20k env steps)", "-", (f"envs-20k/{env}",), 20_000, None,
            f"ddfg train {OLD} env.name={env} run.total_env_steps=20000", "a smoke of learning")
        for env in ("pursuit", "mpe_spread", "lbf", "rware")
    ),
)  # fmt: skip


@dataclass(frozen=True)
class Arm:
    """One arm of a `ddfg report` table: its name there (the paper's runs beside it: those of
    the name before " ("), its runs (STUDY/NAME) and the command that made them."""

    label: str
    runs: tuple[str, ...]
    command: str
    packed_without_config: bool = False  # its runs' archive predates packing config.yaml


# what `ddfg report` reads of a config.yaml, for runs packed without one: their command's
PACKED_WITHOUT_CONFIG = {"env": {"name": "hopp", "penalty": -1.0, "time_penalty": 0.0}}


# issue 34, item 4: the two HO-PP tables through `ddfg report`, p = -1, r = 0; each arm at
# the budget of its shortest run
_RECIPE = "ddfg train --config deploy/configs/recipes/codes-rules.yaml"
_EXP = "ddfg train --config experiments/configs/"


CODES_ARMS = (
    Arm(
        "ddfg (recipes/codes-rules.yaml)",
        ("cp-rank/cand-cr-s3", "cp-rank/cand-cr-s4"),
        f"{_RECIPE} run.seed=K run.total_env_steps=2000000",
    ),
    Arm(
        "ddfg (default training, evaluated on 25 factors)",
        _seeds("cp-rank/cr-u8", 5, 6),
        f"ddfg train {_CR} {_E25} run.seed=K (seeds 5, 6)",
    ),
    Arm(
        "ddfg (rank 1, optimistic: the default until 2026-12-24)",
        ("codes-rules/ddfg4-s0",),
        f"ddfg train {OLD} {_CR} run.total_env_steps=500000",
    ),
    *(
        Arm(
            algo,
            tuple(f"codes-rules-baselines/cr-{algo}-s{k}" for k in range(seeds)),
            f"ddfg train algo.name={algo} {_CR} run.seed=K run.total_env_steps={budget}",
        )
        for algo, budget, seeds in (
            ("dcg", 1_000_000, 2),
            ("sopcg", 1_000_000, 2),
            ("ow_qmix", 1_000_000, 2),
            ("casec", 1_000_000, 2),
            ("vdn", 500_000, 1),
            ("qmix", 500_000, 1),
            ("cw_qmix", 500_000, 1),
            ("qtran", 500_000, 1),
            ("qplex", 500_000, 1),
            ("rmappo", 500_000, 1),
        )
    ),
)
_GRID = "ddfg sweep --config deploy/configs/sweeps/hopp-small.yaml"
STATED_ARMS = (
    Arm("ddfg (default config)", _DENSE,
        "ddfg train run.seed=K run.total_env_steps=1000000 (seeds 7, 8)"),
    Arm("ddfg (default training, evaluated on 25 factors)", _U8,
        f"ddfg train {_E25} run.seed=K"),
    Arm("ddfg (rank 1, optimistic: the default until 2026-12-24)",
        tuple(f"default-2m/ann-s{k}" for k in range(4)), f"ddfg train {OLD} run.seed=K",
        packed_without_config=True),
    Arm("ddfg (recipes/codes-rules.yaml)", ("cp-rank/st-rec-s0",),
        f"{_RECIPE} env.catch_neighbourhood=8 env.mask_occupied=true run.seed=0 "
        "run.total_env_steps=1000000"),
    Arm("ddfg (grid, the default until 2026-12-24)", ("report-small/hopp-small/ddfg-s0",
                                                     "report-small/hopp-small/ddfg-s1"),
        f"ddfg train {OLD} run.total_env_steps=500000 run.seed=K (then the grid's ddfg arm)"),
    *(
        Arm(algo, (f"report-small/hopp-small/{algo}-s0", f"report-small/hopp-small/{algo}-s1"),
            _GRID)
        for algo in ("dcg", "sopcg", "cw_qmix", "vdn", "qmix", "rmappo")
    ),
    Arm("ddfg (CP rank 2, plain MSE)", ("cp-rank/r2mse-s0", "cp-rank/r2mse-s1"),
        f"ddfg train {OLD} algo.cp_rank=2 algo.td_over_weight=1 algo.td_over_weight_finish=null "
        "run.seed=K (stopped: seed 0 at 1.03M, seed 1 at 1.01M)"),
    Arm("ddfg (rank 2, plain MSE, replay 500)", _seeds("cp-rank/st-r2r500", 0, 1),
        f"{_EXP}rank2-stated.yaml run.seed=K run.total_env_steps=1000000 "
        "(seed 1 stopped at 746k)"),
    Arm("ddfg (rank 2, replay 500, early bias)", _seeds("cp-rank/st-r2bias", 0, 1),
        f"{_EXP}rank2-stated-bias.yaml run.seed=K (stopped at 567k, 555k)"),
    Arm("dcg (to 1M)", ("stated-1m/dcg-1m-s0", "stated-1m/dcg-1m-s1"),
        "ddfg train algo.name=dcg run.seed=K run.total_env_steps=1000000 (seed 0 resumed "
        "at 500k, seed 1 from scratch)"),
    *(
        Arm(f"{algo} (to 1M)", _seeds(f"stated-1m/{algo}-1m", 0, 1),
            f"ddfg train algo.name={algo} run.seed=K run.total_env_steps=1000000 (from scratch)")
        for algo in ("sopcg", "cw_qmix", "vdn")
    ),
)  # fmt: skip
HOPP_TABLES = (
    ("The like-for-like table: the code's rules", "codes-rules", CODES_ARMS),
    ("The stated rules", "stated", STATED_ARMS),
)


def hopp_section(
    title: str, name: str, arms, dirs: dict[str, Path], figures: Path | None = None
) -> str:
    """One HO-PP table through ``ddfg report`` with its commands; ``figures``: its figure
    there as ``results_hopp_NAME.png``. Arms whose runs are not committed are left out;
    empty when none is."""
    committed = {a: [r for r in a.runs if r in dirs] for a in arms}
    shown = [a for a in arms if committed[a]]
    if not shown:
        return ""
    labels = {str(dirs[r]): a.label for a in shown for r in committed[a]}
    for a in (a for a in shown if a.packed_without_config):
        algo = {"algo": {"name": a.label.split(" (")[0]}}
        for cfg in (dirs[r] / "config.yaml" for r in committed[a]):
            if not cfg.exists():  # (dirs are a temporary copy of the archives)
                cfg.write_text(yaml.safe_dump(PACKED_WITHOUT_CONFIG | algo))
    with tempfile.TemporaryDirectory() as tmp:
        md = report(list(labels), tmp, labels=labels).strip()
        pngs = sorted(Path(tmp).glob("report_p=*.png"))
        if figures is not None and len(pngs) == 1:
            (figures / f"results_hopp_{name}.png").write_bytes(pngs[0].read_bytes())
    commands = "\n".join(
        f"- {a.label}: `{a.command}` (runs " + ", ".join(f"`{r}`" for r in committed[a]) + ")"
        for a in shown
    )
    return (
        f"## {title} (`ddfg report`)\n\n"
        "p = -1, r = 0, each arm at the budget of its shortest run, the paper's runs clipped "
        f"to the same budget. Figure: `docs/figures/results_hopp_{name}.png`.\n\n"
        + md
        + "\n\nCommands (runs in `experiments/results/STUDY.tar.gz`):\n\n"
        + commands
        + "\n"
    )


# issue 37: SMAX, the SMAC experiment's stand-in; its runs are the study `smax`, one seed each
SMAX_STUDY = "smax"
SMAC_COMMON = (
    "algo.lr_q=0.0005 algo.gamma=0.97 algo.reward_normalisation=false "
    "eval.every_env_steps=20000 eval.episodes=32"
)
SMAX_COMMANDS = (
    ("ddfg (learned graph)", "ddfg train --config deploy/configs/recipes/smac.yaml "
     '"env.kwargs={map_name: MAP}" run.total_env_steps=2000000'),
    ("ddfg (uniform graph)", "ddfg train --config deploy/configs/recipes/smac.yaml "
     '"env.kwargs={map_name: MAP}" algo.graph_policy=random run.total_env_steps=2000000'),
    ("qmix, dcg", 'ddfg train algo.name=ALGO env.name=smax "env.kwargs={map_name: MAP}" '
     f"{SMAC_COMMON} run.total_env_steps=2000000"),
)  # fmt: skip


def smax_section(dirs: dict[str, Path], figures: Path | None = None) -> str:
    """The SMAX study through ``ddfg report`` (its table and DDFG's graph table), with the
    commands; ``figures``: copy its figures there as ``report_smax_*.png``. Empty when the
    study is not committed."""
    runs = [d for k, d in sorted(dirs.items()) if k.startswith(f"{SMAX_STUDY}/")]
    if not runs:
        return ""
    with tempfile.TemporaryDirectory() as tmp:
        md = report(runs, tmp).strip()
        if figures is not None:
            for png in sorted(Path(tmp).glob("report_smax_*.png")):
                (figures / png.name).write_bytes(png.read_bytes())
    names = ", ".join(f"`{Path(r).name}`" for r in runs)
    commands = "\n".join(f"- {arm}: `{cmd}`" for arm, cmd in SMAX_COMMANDS)
    return (
        "## SMAX: the paper's SMAC experiment on JaxMARL's SMAX\n\n"
        "`run.mode=processes` (2 actors x 16 envs), seed 0, one seed per arm: an anecdote, "
        f"not a ranking (runs {names} in `experiments/results/{SMAX_STUDY}.tar.gz`). "
        "Statistic: each run's greedy win rate over its last 5% of evaluations (32 episodes "
        "every 20k env steps), the paper's SMAC runs of the same map clipped to the same "
        "budget. Figures: `docs/figures/report_smax_MAP.png`, DDFG's graph "
        "`report_smax_MAP_graph.png`.\n\n"
        + md
        + "\n\nCommands (MAP = 3s5z, 5m_vs_6m):\n\n"
        + commands
        + "\n"
    )


def _extract(tmp: Path) -> dict[str, Path]:
    """Every archive unpacked under ``tmp``: ``STUDY/...`` -> its run dir."""
    dirs = {}
    for archive in sorted(RESULTS.glob("*.tar.gz")):
        with tarfile.open(archive) as tar:
            tar.extractall(tmp, filter="data")
    for metrics in tmp.rglob("metrics.jsonl"):
        dirs[metrics.parent.relative_to(tmp).as_posix()] = metrics.parent
    return dirs


def _stat(values: list[float]) -> str:
    if not values:
        return "-"
    if len(values) == 1:
        return f"{values[0]:.1f}"
    return f"{statistics.mean(values):.1f} ± {statistics.pstdev(values):.1f}"


def _firsts(curves: list) -> str:
    out = [first_above(c, 10) for c in curves]
    return ", ".join("never" if s is None else f"{s / 1000:.0f}k" for s in out) or "-"


def render(figures: Path | None = None) -> str:
    """docs/results.md's text; ``figures``: write the SMAX section's figures there."""
    lines = [
        "# Results",
        "",
        "Every documented result, generated by `python -m experiments.tools.results_doc` from",
        "the run artefacts in `experiments/results/` (one archive per study; how each was",
        "found: `experiments/README.md`, run by run: `experiments/log.md`).",
        "",
        "HO-Predator-Prey, 9 agents, 6 prey, r = 0, `run.mode=processes` (2 actors x 16 envs).",
        "**Rules**: *stated* = the paper's text (catch with a prey in any of the 8 neighbouring",
        "cells, moves into occupied cells masked; our default); *the code's* = the code behind",
        "the paper's curves (`env.catch_neighbourhood=4 env.mask_occupied=false`). **Statistic**:",
        "each run's mean greedy test return over its last 5% of evaluations (10 episodes every",
        "2k env steps) up to the budget, mean ± std over seeds (the paper's statistic); the",
        "paper's runs are its result files clipped to the same budget. One seed is an anecdote.",
        "",
        "| result | rules | ours | seeds | budget | first > 10 (ours) | the paper's | its seeds "
        "| its first > 10 | command | note |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        dirs = _extract(Path(tmp))
        for row in ROWS:
            have = [dirs[r] for r in row.runs if r in dirs]
            if not have:
                continue  # not (yet) committed: no row
            ours = [clip(run_curve(d), row.budget) for d in have]
            reached = min(c[-1][0] for c in ours if c)
            partial = reached < 0.98 * row.budget  # a run still going: all at its step
            clip_at = reached if partial else row.budget
            ours = [clip(c, clip_at) for c in ours]
            paper_cell, paper_n, paper_first = "-", "-", "-"
            if row.paper:
                try:
                    paper = [clip(c, clip_at) for c in load_paper(*row.paper).values()]
                except ValueError:
                    paper = []
                if paper:
                    paper_cell = _stat([last_share_mean(c) for c in paper if c])
                    paper_n, paper_first = str(len(paper)), _firsts(paper)
            budget = (
                f"{row.budget / 1e6:g}M" if row.budget >= 1_000_000 else f"{row.budget // 1000}k"
            )
            seeds = ", ".join(
                r.rsplit("-s", 1)[-1] if "-s" in r else "-" for r in row.runs[: len(have)]
            )
            lines.append(
                f"| {row.what} | {row.rules} | {_stat([last_share_mean(c) for c in ours if c])} "
                f"| {seeds} | {f'{reached // 1000}k of {budget}' if partial else budget} "
                f"| {_firsts(ours)} | {paper_cell} | {paper_n} "
                f"| {paper_first} | `{row.command}` | {row.note} |"
            )
        hopp = [hopp_section(t, n, arms, dirs, figures) for t, n, arms in HOPP_TABLES]
        smax = smax_section(dirs, figures)
    extra = [x.rstrip() for x in (*hopp, smax) if x]
    return "\n".join(lines + ["", NOTES] + [y for x in extra for y in ("", x)]) + "\n"


NOTES = """## Reading the table

- **The default DDFG** (training since 2026-12-24: CP rank 2, the paper's plain MSE, a
  per-episode action bias over the first 200k env steps, DCG's replay of 500 episodes, 2
  gradient steps per new episode; since 2026-12-25 its greedy evaluation draws 84 uniform
  factors instead of training's 25; experiments/log.md §11-§14, §18) leaves the "never
  catch" plateau on both rule sets. On the stated rules, seeds 7 and 8 that no run had
  used: 54.9 ± 0.8 at 500k (DCG 52.8 ± 0.4) and 56.2 ± 0.1 at 1M, above SOPCG (55.8 ± 0.2),
  CW-QMIX (54.7 ± 0.1) and DCG over its two seeds (28.4 ± 28.4: seed 0 56.7, seed 1 never
  leaves the plateau). The same training evaluated on 25 factors (seeds 0, 1, which the
  config was chosen on): 53.1 ± 0.2 at 500k, 55.4 ± 0.1 at 1M, 56.4 ± 0.1 at 2M; on the
  code's rules (seeds 5, 6, unseen) past 10 at 216k and 218k (the paper's 111k-289k) and
  56.0 ± 0.2 at 2M (the paper's 44.7 ± 6.1). Paired on the same checkpoints and start
  states, the 84 factors add 1.2 and 1.9 at 500k, 0.5 and 1.1 at 1M, 0.5 at 2M (§18).
- **On the stated rules our ordering is not the paper's.** In its runs at p = -1 only DDFG
  leaves the plateau by 500k; in ours DCG, SOPCG, CW-QMIX and one VDN seed leave it too. The
  default until 2026-12-24 (rank 1, the optimistic Q loss annealed to the plain MSE over
  300k-1M) stood 24 below DCG at 500k (28.8) and reached 45 by 2M; on the code's rules it and
  VDN stay on the plateau, as the paper's VDN does: the paper's ordering is a property of its
  code's rules, where a capture needs agents that keep catching.
- **DDFG's CP rank decides whether the plain MSE leaves the plateau.** At rank 1 (the
  paper's code) a pair's table a(u_i) b(u_j) cannot hold "both catch: good, one: bad", and
  DDFG needs the optimistic loss; at rank 2 the paper's plain MSE takes it off the plateau
  on the stated rules (50.5 ± 0.2 at 500k, 54.2 ± 1.3 at 1M, replay 5000, no bias; DCG's
  symmetric pair tables are rank 2 too), and the codes-rules recipe needs no optimism
  (experiments/log.md §11, §12). The small replay and the early bias take both seeds off
  it early; the second gradient step per episode brings the level to DCG's at 500k (§13).
- **On the code's rules (the like-for-like table) every baseline of ours stays on the
  plateau** (to 1M: DCG, SOPCG, OW-QMIX and CASEC on 2 seeds; to 500k:
  VDN, QMIX, CW-QMIX, QTRAN, QPLEX, RMAPPO on 1), each inside the paper's seed range: the
  paper's VDN, QMIX, CW-QMIX, QTRAN, QPLEX and RMAPPO stay at 0 too, and its DCG, SOPCG,
  OW-QMIX and CASEC pass 10 by 1M on 2 of 4, 1 of 3, 1 of 4 and 1 of 2 seeds (CASEC at
  926k). Of ours, only DDFG leaves it there (the default; `recipes/codes-rules.yaml`).
- Two seeds say which methods leave the plateau, not by how much one beats another; one
  seed is an anecdote. "first > 10" is each seed's first evaluation above 10.
- The learned graph leads the uniform one only where coverage matters (6 factors instead of
  25) and the graph policy sees who stands where (`env.state_positions=true`); on the
  default 25 factors a learned graph matches the uniform one (`experiments/README.md`)."""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="exit 1 when docs/results.md is stale")
    args = ap.parse_args(argv)
    text = render(None if args.check else FIGURES)
    if args.check:
        same = OUT.exists() and OUT.read_text() == text
        print("docs/results.md is current" if same else "docs/results.md is stale")
        return 0 if same else 1
    OUT.write_text(text)
    print(f"wrote {OUT.relative_to(ROOT)} ({len(text)} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
