"""``ddfg compare``: the paper's statistic and plateau exits, on synthetic curves and on the
committed paper data (its own table's figures)."""

from __future__ import annotations

import gzip
import json

import pytest

from ddfg.analysis.compare import PAPER_CURVES, first_above, last_share_mean, load_paper
from launch.cli import main


def _paper_csv(path, rows):
    with gzip.open(path, "wt") as f:
        f.write("env,setting,algo,seed,env_steps,value\n")
        for r in rows:
            f.write(",".join(str(x) for x in r) + "\n")


def _run(path, points):
    path.mkdir(parents=True)
    (path / "metrics.jsonl").write_text(
        "".join(
            json.dumps({"env_steps": s, "wall_time": 1.0, "test_return_mean": v}) + "\n"
            for s, v in points
        )
    )


def test_statistic_plateau_exits_and_copies_counted_once(tmp_path):
    curve = [(1000 * k, float(k)) for k in range(1, 41)]  # 1..40
    assert last_share_mean(curve) == pytest.approx((39 + 40) / 2)  # 5% of 40 = 2 points
    assert first_above(curve, 10) == 11_000 and first_above(curve, 99) is None
    rows = [
        ("Predator_prey", "p=-1_r=0", "ddfg", seed, s, v) for seed in (1, 2) for s, v in curve
    ]  # seed 2: a copy of seed 1
    rows += [("Predator_prey", "p=-1_r=0", "ddfg", 3, s, 0.0) for s, _ in curve]
    rows += [("Predator_prey", "p=-1_r=0", "vdn", 1, s, 0.0) for s, _ in curve]
    csv = tmp_path / "c.csv.gz"
    _paper_csv(csv, rows)
    assert sorted(load_paper("p=-1_r=0", path=csv)) == ["1", "3"]
    with pytest.raises(ValueError, match="there are: ddfg, vdn"):
        load_paper("p=-1_r=0", algo="qmix", path=csv)
    with pytest.raises(ValueError, match="there are: p=-1_r=0"):
        load_paper("p=-2_r=0", path=csv)


def test_the_paper_file_is_read_once_yet_a_rewritten_file_is_read_again(tmp_path):
    """load_paper keeps the parsed file (a report asks it dozens of times): what a caller
    does to a returned curve never reaches the next caller, and a file rewritten in place
    (another size) gives its new runs."""
    csv = tmp_path / "c.csv.gz"
    _paper_csv(csv, [("Predator_prey", "p=-1_r=0", "ddfg", 1, 1000, 5.0)])
    first = load_paper("p=-1_r=0", path=csv)
    first["1"].append((2000, 99.0))
    first["9"] = []
    assert load_paper("p=-1_r=0", path=csv) == {"1": [(1000, 5.0)]}
    _paper_csv(
        csv,
        [
            ("Predator_prey", "p=-1_r=0", "ddfg", 1, 1000, 7.0),
            ("Predator_prey", "p=-1_r=0", "ddfg", 2, 1000, 8.25),
        ],
    )
    assert load_paper("p=-1_r=0", path=csv) == {"1": [(1000, 7.0)], "2": [(1000, 8.25)]}


def test_compare_cli_prints_both_tables_and_writes_the_figure(tmp_path, capsys):
    csv = tmp_path / "c.csv.gz"
    _paper_csv(
        csv, [("Predator_prey", "p=0_r=0", "ddfg", 1, 2000 * k, 3.0 * k) for k in range(1, 21)]
    )
    _run(tmp_path / "a", [(2000 * k, 2.0 * k) for k in range(1, 21)])
    _run(tmp_path / "b", [(2000 * k, 0.0) for k in range(1, 21)])
    out = tmp_path / "cmp.png"
    assert (
        main(
            [
                "compare",
                str(tmp_path / "a"),
                str(tmp_path / "b"),
                "--paper",
                "p=0_r=0",
                "--curves",
                str(csv),
                "--out",
                str(out),
                "--max-steps",
                "30000",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    paper, ours = [
        x for x in text.splitlines() if x.startswith("| paper") or x.startswith("| ours")
    ]
    assert "| 1 | 30k | 45.0 ± 0.0 |" in paper, paper  # clipped at 30k: last point 15 * 3
    assert "| 2 | 30k | 15.0 ± 15.0 | 30.0, 0.0 |" in ours, ours
    assert "| 12k, never |" in ours  # first > 10: a passes at 12k, b never
    assert out.stat().st_size > 0


def test_the_committed_paper_curves_give_the_papers_plateau_exits():
    runs = load_paper("p=-1_r=0", path=PAPER_CURVES)
    assert len(runs) == 4  # seeds 1 and 2 are one run filed twice
    exits = sorted(round(first_above(c, 10), -3) for c in runs.values())
    assert exits == [111_000, 149_000, 287_000, 289_000]


def test_compare_group_labels_may_hold_an_equals_sign_and_missing_runs_are_named(tmp_path, capsys):
    csv = tmp_path / "c.csv.gz"
    _paper_csv(
        csv, [("Predator_prey", "p=0_r=0", "ddfg", 1, 2000 * k, 3.0 * k) for k in range(1, 21)]
    )
    _run(tmp_path / "a", [(2000 * k, 2.0 * k) for k in range(1, 21)])
    common = ["--paper", "p=0_r=0", "--curves", str(csv), "--out", str(tmp_path / "x.png")]
    assert main(["compare", "--group", f"p=0, seed 1={tmp_path / 'a'}", *common]) == 0
    assert "| p=0, seed 1 | 1 |" in capsys.readouterr().out
    gone = tmp_path / "gone"
    assert main(["compare", "--group", f"ours={tmp_path / 'a'},{gone}", *common]) == 2
    err = capsys.readouterr().err
    assert str(gone) in err and "no metrics.jsonl" in err, err
