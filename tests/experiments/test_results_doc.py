"""docs/results.md is what `python -m experiments.tools.results_doc` makes from the committed
results now: a run packed into experiments/results/ without regenerating it fails here."""

from __future__ import annotations

import pytest

from experiments.tools import results_doc

pytestmark = pytest.mark.slow


def test_the_results_doc_is_current():
    assert results_doc.OUT.read_text() == results_doc.render(), (
        "docs/results.md is stale: python -m experiments.tools.results_doc"
    )


def test_every_row_names_runs_that_are_committed_or_pending():
    """A row whose runs are all missing is left out (a run not yet packed); a row with a
    typo in a run name must not vanish silently: every name is in an archive or in the
    list of runs still going."""
    import tarfile

    committed = set()
    for archive in results_doc.RESULTS.glob("*.tar.gz"):
        with tarfile.open(archive) as tar:
            committed |= {m.name.rsplit("/", 1)[0] for m in tar if m.name.endswith("metrics.jsonl")}
    pending = results_doc.PENDING
    arms = [a for _, _, arms in results_doc.HOPP_TABLES for a in arms]
    for run in [r for row in results_doc.ROWS for r in row.runs] + [
        r for a in arms for r in a.runs
    ]:
        assert run in committed or run in pending, run


def test_the_smax_section_is_ddfg_reports_table_with_its_commands(tmp_path):
    import json

    import yaml

    dirs = {}
    for name, algo, won in (("smax-3s5z-learned", "ddfg", 0.75), ("smax-3s5z-qmix", "qmix", 0.5)):
        d = tmp_path / name
        d.mkdir()
        a = {"name": algo, **({"graph_policy": "learned"} if algo == "ddfg" else {})}
        env = {"name": "smax", "kwargs": {"map_name": "3s5z"}}
        (d / "config.yaml").write_text(yaml.safe_dump({"env": env, "algo": a}))
        lines = [
            {"env_steps": i * 20_000, "wall_time": i, "test_battle_won_mean": won * (i > 10)}
            for i in range(21)
        ]
        (d / "metrics.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
        dirs[f"smax/{name}"] = d
    dirs["other/x"] = tmp_path / "x"  # another study's run is not SMAX's
    assert results_doc.smax_section({"other/x": tmp_path / "x"}) == ""
    figures = tmp_path / "figures"
    figures.mkdir()
    md = results_doc.smax_section(dirs, figures)
    assert md.startswith("## SMAX") and "SMAX (JaxMARL) is not SMAC" in md
    assert "| 3s5z | ddfg (learned graph) | 1 | 400k | 0.75 |" in md
    assert "| 3s5z | qmix | 1 | 400k | 0.50 |" in md
    assert "deploy/configs/recipes/smac.yaml" in md and "algo.graph_policy=random" in md
    assert (figures / "report_smax_3s5z.png").stat().st_size > 10_000
