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
    pending = {
        r for row in results_doc.ROWS for r in row.runs if r.startswith("codes-rules-baselines/")
    }
    for row in results_doc.ROWS:
        for run in row.runs:
            assert run in committed or run in pending, run
