"""experiments.tools.results (the study archives) and experiments.tools.figures (the
README's figures and tables regenerated from them)."""

from __future__ import annotations

import json

import pytest

from experiments.tools import figures, results


def _run(path, returns, step=2000):
    path.mkdir(parents=True)
    lines = [
        {"env_steps": i * step, "wall_time": float(i), "test_return_mean": r}
        for i, r in enumerate(returns)
    ]
    (path / "metrics.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    (path / "config.yaml").write_text("env: {name: hopp}\n")
    return path


def test_an_archive_round_trips_byte_for_byte_and_packs_reproducibly(tmp_path):
    root = tmp_path / "results"
    a = _run(tmp_path / "runs" / "toy-s0", [0.0, 5.0, 12.0])
    b = _run(tmp_path / "runs" / "toy-s1", [0.0, 31.0])
    first = results.pack("toy", [a, b], root).read_bytes()
    assert results.runs("toy", root) == ["toy-s0", "toy-s1"]
    out = results.extract("toy", tmp_path / "x", root)
    assert (out / "toy-s0" / "metrics.jsonl").read_bytes() == (a / "metrics.jsonl").read_bytes()
    assert (out / "toy-s1" / "config.yaml").exists()
    assert results.pack("toy", [b], root).read_bytes() == first  # same runs again: same bytes
    with pytest.raises(FileNotFoundError, match="no study 'nope'.*studies: toy"):
        results.read("nope", root)


def test_figures_regenerates_a_figure_and_the_readme_table_from_an_archive(tmp_path):
    """A toy study, a ``ddfg compare`` entry and a window-means entry: the figure is
    written, and the tables land between the README's markers (the rest kept)."""
    root = tmp_path / "results"
    runs = [_run(tmp_path / "runs" / f"toy-s{k}", [-5.0, 0.0, 10.0 + k, 40.0]) for k in (0, 1)]
    results.pack("toy", runs, root)
    spec = {
        "toy_cmp": figures.Compare("p=-1_r=0", None, (("toy arm", ("toy-s0", "toy-s1")),)),
        "toy_win": figures.Windows("p=-1_r=0", 4000, 8000, (("seed 0", "toy-s0"),)),
    }
    readme = tmp_path / "README.md"
    readme.write_text(
        "# toy\n\n<!-- table:toy_cmp -->\nold\n<!-- /table:toy_cmp -->\n\nkept\n"
        "<!-- table:toy_win -->\n<!-- /table:toy_win -->\n"
    )
    dest = {"experiments": tmp_path / "figs"}
    tables = figures.regenerate(root=root, readme=readme, figures=spec, dest=dest)
    assert (tmp_path / "figs" / "toy_cmp.png").stat().st_size > 1000
    text = readme.read_text()
    assert "old" not in text and "kept" in text and tables["toy_cmp"] in text
    # the last 5% of 4 evaluations is the last one (40); first > 10: seed 1's third (11 at
    # 4k), seed 0's fourth (its third is exactly 10)
    row = next(x for x in tables["toy_cmp"].splitlines() if x.startswith("| toy arm"))
    assert "| 40.0 ± 0.0 | 40.0, 40.0 | 6k, 4k |" in row
    assert "| 0k-4k | -2.5 |" in tables["toy_win"] and "| 4k-8k | 25.0 |" in tables["toy_win"]


def test_a_real_study_gives_the_logs_numbers(tmp_path):
    """The default at p = 0, seed 2, 200k (log §4): last 5% 52.4, the paper's 46.2 ± 6.1."""
    tables = figures.regenerate(["default_p0_s2"], out=tmp_path)
    assert (tmp_path / "default_p0_s2.png").exists()
    assert (tmp_path / "default_p0_s2.md").read_text().strip() == tables["default_p0_s2"]
    rows = tables["default_p0_s2"].splitlines()
    assert "| 46.2 ± 6.1 |" in rows[2] and "| 52.4 ± 0.0 | 52.4 | 2k | 2k | 2k |" in rows[3]


def test_every_run_an_entry_names_is_in_one_archive():
    where = figures.index()
    for name, spec in figures.FIGURES.items():
        if isinstance(spec, figures.Compare):
            named = [n for _, ns in spec.groups for n in ns]
        elif isinstance(spec, figures.Windows):
            named = [n for _, n in spec.runs]
        elif isinstance(spec, figures.Curves):
            named = list(spec.runs)
        else:
            continue
        missing = [n for n in named if n not in where]
        assert not missing, (name, missing)
