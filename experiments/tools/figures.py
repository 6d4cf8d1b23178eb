"""Every figure and table of experiments/README.md (and the learning-curve figures the user
docs show, docs/figures/), regenerated from the study archives in experiments/results/.

    python -m experiments.tools.figures                      # the README's, in place
    python -m experiments.tools.figures --docs               # and the user docs' figures
    python -m experiments.tools.figures --only positions_4seeds default_p0_s2
    python -m experiments.tools.figures --out /tmp/figs      # elsewhere, README untouched
    python -m experiments.tools.figures --list

In place, a figure goes to experiments/figures/NAME.png (``docs/figures/`` for the user
docs' ones, made only with ``--docs`` or ``--only``: their committed PNGs were drawn from
the run dirs of the time, whose names are their legends) and a table between the
``<!-- table:NAME -->`` and ``<!-- /table:NAME -->`` lines of experiments/README.md (a
table the README does not show is only printed); with ``--out DIR`` both go to DIR
(NAME.png, NAME.md). Each entry below says which command of
experiments/log.md made it first: ``ddfg compare`` (groups of runs beside the paper's
seeds: last 5%, first steps above 10 / 30 / 40, mean and min-max band), a window-means
table (``experiments.tools.window_means``), ``ddfg report``, ``ddfg plot``, or the plateau
arms of ``experiments.tools.fidelity_table``. Runs are named as in the log; each lives in
one archive (``python -m experiments.tools.results list``).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from ddfg.analysis.compare import compare
from ddfg.analysis.plot import plot_runs
from ddfg.analysis.report import report
from experiments.tools import fidelity_table, results, window_means
from experiments.tools.doc_sections import replace_section

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "experiments" / "README.md"
DEST = {"experiments": ROOT / "experiments" / "figures", "docs": ROOT / "docs" / "figures"}
P1 = "p=-1_r=0"  # HO-PP p = -1, no time penalty: the paper's setting of most runs


@dataclasses.dataclass(frozen=True)
class Compare:
    """``ddfg compare --paper SETTING --max-steps N --group LABEL=RUN,... --out NAME.png``."""

    setting: str
    max_steps: int | None
    groups: tuple[tuple[str, tuple[str, ...]], ...]  # (label, run names)
    where: str = "experiments"


@dataclasses.dataclass(frozen=True)
class Windows:
    """The mean test return per window of env steps, runs beside the paper's (table only)."""

    setting: str
    every: int
    upto: int
    runs: tuple[tuple[str, str], ...]  # (column label, run name)
    start: int = 0


@dataclasses.dataclass(frozen=True)
class Curves:
    """``ddfg plot RUN... --out NAME.png``: test return against env steps and wall time."""

    runs: tuple[str, ...]
    where: str = "docs"


@dataclasses.dataclass(frozen=True)
class Report:
    """``ddfg report STUDY/RUNS/* --out DIR``: the paper's table and one figure per setting
    (the figure of ``setting`` is NAME.png)."""

    study: str
    runs: str  # the folder of run dirs inside the study
    setting: str
    where: str = "docs"


@dataclasses.dataclass(frozen=True)
class Arms:
    """The plateau arms of log §2: ``experiments.tools.fidelity_table`` on its study."""

    where: str = "experiments"


def _seeds(prefix: str, *seeds: int) -> tuple[str, ...]:
    return tuple(f"{prefix}-s{k}" for k in seeds)


ANN = _seeds("ann", 0, 1, 2, 3)
UDIS6, LPM6 = _seeds("udis6", 1, 2, 3, 4), _seeds("lpm6", 1, 2, 3, 4)

# name -> what makes it (figure NAME.png and, for all but Curves, table NAME)
FIGURES: dict[str, Compare | Windows | Curves | Report | Arms] = {
    # log §2: the plateau at p = -1, 300k (README: "The plateau")
    "fidelity_p-1_300k": Arms(),
    # log §4, §4.1, §4.3, §4.15: the optimistic loss, annealed; the 2M figure
    "fidelity_p-1_2m": Compare(P1, 2_000_000, (("ours (anneal 0.1 -> 1 over 300k-1M)", ANN[:3]),)),
    "default_seed3_2m": Compare(P1, 2_000_000, (("default seeds 0 to 3", ANN),)),
    "windows_default_2m": Windows(
        P1, 200_000, 2_000_000, tuple((f"seed {k}", ANN[k]) for k in range(4))
    ),
    "fidelity_p-1.5_2m": Compare(
        "p=-1.5_r=0", 2_000_000, (("ours (the default)", _seeds("ann-p15", 1, 2)),)
    ),
    "default_p05_s2": Compare("p=-0.5_r=0", 200_000, (("the default, seed 2", ("dp05-s2",)),)),
    "default_p0_s2": Compare("p=0_r=0", 200_000, (("the default, seed 2", ("dp0-s2",)),)),
    "late_pessimism_paper_rules": Compare(
        P1,
        2_000_000,
        (
            ("default seeds 0 to 3", ANN),
            ("late pessimism (weight 3 from 1M) seed 4", ("late3-s4",)),
        ),
    ),
    # log §4.2, §4.4: the learned graph against the uniform one, 25 factors
    "fidelity_learned_vs_uniform_1m": Compare(
        P1,
        1_000_000,
        (
            ("learned graph (batch baseline)", ("lann-s1",)),
            ("learned graph, order baseline", ("lpo-s1",)),
            ("uniform graph (default)", ("ann-s1",)),
        ),
    ),
    "fidelity_distinct_vs_uniform_1m": Compare(
        P1,
        1_000_000,
        (
            ("learned graph, distinct draws", _seeds("ldis", 1, 2)),
            ("uniform graph (default)", ANN[1:3]),
            ("learned graph, with replacement (batch baseline)", ("lann-s1",)),
        ),
    ),
    # log §4.6-§4.9: the env rules of the code behind the paper's curves
    "explore_bias_codes_rules": Compare(
        P1,
        650_000,
        (
            ("bias s3 (s0 s1)", _seeds("ebA3-4", 0, 1)),
            ("bias s3 on 30% (s0)", ("ebP3-4-s0",)),
            ("default (s0)", ("ddfg4-s0",)),
        ),
    ),
    "codes_rules_config": Compare(
        P1,
        1_000_000,
        (
            ("the recipe before its late weight (s0 s1)", _seeds("ebT3off-4", 0, 1)),
            ("bias s3 optimism to 1M (s0 s1)", _seeds("ebA3-4", 0, 1)),
            ("default (s0)", ("ddfg4-s0",)),
        ),
    ),
    "late_pessimism": Compare(
        P1,
        2_000_000,
        (
            ("codes-rules with late pessimism (s0 s1)", _seeds("p700-4", 0, 1)),
            ("plain MSE from 700k (s0 s1)", _seeds("ebT3off-4", 0, 1)),
        ),
    ),
    "codes_rules_2m": Compare(
        P1,
        2_000_000,
        (
            (
                "codes-rules.yaml (seeds 0, 1 branched at 700k; seed 2 from scratch)",
                ("p700-4-s0", "p700-4-s1", "cr-s2"),
            ),
        ),
    ),
    "cr-s2_2m": Compare(P1, 2_000_000, (("codes-rules.yaml from scratch, seed 2", ("cr-s2",)),)),
    # log §4.10-§4.18: a sparse budget of 6 factors
    "sparse6_1m": Compare(
        P1,
        1_000_000,
        (
            ("uniform, 6 factors", ("udis6-s2",)),
            ("learned, 6 factors, lr 1e-5", ("ldis6-s2",)),
            ("learned, 6 factors, lr 1e-4 (branch at 300k)", ("ldis6g4-s2",)),
            ("learned, 6 factors, lr 1e-4, interaction (branch at 300k)", ("ldis6i4-s2",)),
        ),
    ),
    "team_uniform_seeds": Compare(
        P1,
        1_000_000,
        (
            ("uniform graph 6 factors seeds 1 2 3", UDIS6[:3]),
            ("team advantage uniform judges seeds 1 2 3", _seeds("ltu6", 1, 2, 3)),
        ),
    ),
    "positions_seeds": Compare(
        P1,
        1_000_000,
        (
            ("uniform graph 6 factors seeds 1 3", UDIS6[0::2]),
            ("team advantage no positions seeds 1 3", _seeds("ltu6", 1, 3)),
            ("marginal advantage with positions seeds 1 3", LPM6[0::2]),
        ),
    ),
    "chained_seeds": Compare(
        P1,
        1_000_000,
        (
            ("uniform graph seeds 1 3", UDIS6[0::2]),
            ("marginal advantage with positions seeds 1 3", LPM6[0::2]),
            ("chained draws with positions seeds 1 3", _seeds("lpc6", 1, 3)),
        ),
    ),
    "positions_4seeds": Compare(
        P1,
        1_000_000,
        (
            ("uniform graph, 6 factors, seeds 1-4", UDIS6),
            ("marginal advantage with positions, seeds 1-4", LPM6),
        ),
    ),
    # the user docs (docs/results.md, README.md): their runs' curves and the reduced grid
    "report_p=-1_r=0": Report("report-small", "hopp-small", P1),
    "hopp_200k": Curves(("hopp_200k",)),
    "hopp_2m": Curves(("hopp_2m",)),
    "hopp_2m_continued": Curves(("hopp_2m_continued",)),
    "hopp_2m_partial": Curves(("hopp_2m_partial",)),
    "hopp_2m_seeds": Curves(("hopp_2m", "hopp_2m_seed1")),
    "hopp_penalties_200k": Curves(("hopp_local_p0", "hopp_local_p-0.5", "hopp_processes_p-0.5")),
    **{f"env_{e}_20k": Curves((e,)) for e in ("pursuit", "mpe_spread", "lbf", "rware")},
}


def index(root: Path = results.RESULTS) -> dict[str, str]:
    """Run name -> the study whose archive holds it (names are unique across studies)."""
    out: dict[str, str] = {}
    for study in results.studies(root):
        for name in results.runs(study, root):
            if name in out:
                raise ValueError(f"run {name!r} is in two studies: {out[name]}, {study}")
            out[name] = study
    return out


def make(name: str, spec, studies: results.Studies, where: dict[str, str], out: Path) -> str | None:
    """Write figure ``out/NAME.png``; return its table (markdown), if it has one."""
    run = lambda n: studies.run(where[n], n)  # noqa: E731
    png = out / f"{name}.png"
    if isinstance(spec, Compare):
        groups = {label: [run(n) for n in names] for label, names in spec.groups}
        return compare(groups, spec.setting, out=png, max_steps=spec.max_steps)
    if isinstance(spec, Windows):
        labels, names = zip(*spec.runs)
        return window_means.table(
            [run(n) for n in names], spec.setting, spec.every, spec.start, spec.upto, list(labels)
        )
    if isinstance(spec, Curves):
        plot_runs([run(n) for n in spec.runs], png)
        return None
    if isinstance(spec, Report):
        dirs = sorted((studies.study(spec.study) / spec.runs).iterdir())
        tmp = out / f".{name}"
        md = report(dirs, tmp)
        (tmp / f"report_{spec.setting}.png").replace(png)
        for f in tmp.iterdir():
            f.unlink()
        tmp.rmdir()
        return md.strip()
    if isinstance(spec, Arms):
        return fidelity_table.table(studies.study(fidelity_table.STUDY), figure=png)
    raise TypeError(f"{name}: unknown kind {type(spec).__name__}")


def regenerate(
    names: list[str] | None = None,
    docs: bool = False,
    out: Path | None = None,
    root: Path = results.RESULTS,
    readme: Path = README,
    figures: dict | None = None,
    dest: dict[str, Path] | None = None,
) -> dict[str, str | None]:
    """Make ``names`` (default: every entry of ``figures``, default FIGURES, but the user
    docs' ones unless ``docs``); returns {name: table or None}. ``out``: figures and tables
    there; else in place (figures into ``dest[where]``, default DEST, the tables into
    ``readme``'s markers where it has them)."""
    figures = FIGURES if figures is None else figures
    dest_of = DEST if dest is None else dest
    unknown = sorted(set(names or ()) - set(figures))
    if unknown:
        raise SystemExit(f"unknown: {', '.join(unknown)} (--list names them)")
    where = index(root)
    tables: dict[str, str | None] = {}
    with results.Studies(root) as studies:
        default = [n for n, f in figures.items() if docs or getattr(f, "where", "") != "docs"]
        for name in names or default:
            spec = figures[name]
            to = Path(out) if out is not None else dest_of[getattr(spec, "where", "experiments")]
            to.mkdir(parents=True, exist_ok=True)
            tables[name] = table = make(name, spec, studies, where, to)
            if table is None:
                continue
            if out is not None:
                (to / f"{name}.md").write_text(table + "\n")
            else:
                begin, end = f"<!-- table:{name} -->", f"<!-- /table:{name} -->"
                if readme.exists() and begin in readme.read_text():
                    replace_section(readme, begin, end, table)
    return tables


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", metavar="NAME", help="these entries only")
    ap.add_argument("--out", type=Path, help="write figures and tables here instead")
    ap.add_argument("--docs", action="store_true", help="the user docs' figures too")
    ap.add_argument("--list", action="store_true", help="name every entry and what makes it")
    args = ap.parse_args(argv)
    if args.list:
        for name, spec in FIGURES.items():
            print(f"{name}: {type(spec).__name__}")
        return
    for name, table in regenerate(args.only, args.docs, args.out).items():
        print(f"## {name}\n\n{table}\n" if table else f"## {name} (figure only)\n")


if __name__ == "__main__":
    main()
