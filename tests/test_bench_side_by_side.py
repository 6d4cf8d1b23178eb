"""`make bench BASELINE=REV`: the side-by-side runner's joins, ratios and document splicing,
and one real side-by-side run of a tiny module on two commits of a scratch repository."""

from __future__ import annotations

import subprocess
import textwrap

import pytest

from bench import side_by_side as sbs


def test_ratio_direction_follows_the_unit():
    assert sbs.better_ratio(300.0, 150.0, "ms") == 2.0  # half the time: 2x better
    assert sbs.better_ratio(400.0, 800.0, "env steps/s") == 2.0  # twice the rate
    assert sbs.better_ratio(100.0, 200.0, "MB") == 0.5  # twice the memory: worse
    assert sbs.better_ratio(0.0, 1.0, "ms") is None


def test_join_takes_medians_per_tree_and_keeps_common_figures_only():
    rec = lambda n, v, u="ms": {"name": n, "value": v, "unit": u}  # noqa: E731
    rounds = {
        "base": [[rec("a", 10), rec("old_only", 1)], [rec("a", 30)], [rec("a", 20)]],
        "new": [[rec("a", 5), rec("b", 1)], [rec("a", 4)], [rec("a", 6)]],
    }
    rows = sbs.join(rounds)
    assert [r["name"] for r in rows] == ["a"]
    assert rows[0]["base"] == 20 and rows[0]["new"] == 5 and rows[0]["better"] == 4.0


def test_splice_replaces_the_block_and_a_plain_render_keeps_it():
    doc = "# Benchmarks\n\ntext\n<!-- bench-data: {} -->\n"
    one = sbs.splice(doc, f"{sbs.START}\nold\n{sbs.END}")
    assert one.index("old") < one.index("<!-- bench-data:")
    two = sbs.splice(one, f"{sbs.START}\nnew\n{sbs.END}")
    assert "old" not in two and two.count(sbs.START) == 1 and "new" in two
    assert sbs.existing(two) == f"{sbs.START}\nnew\n{sbs.END}"
    assert sbs.existing(doc) is None


def test_an_unknown_baseline_is_named(tmp_path):
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    with pytest.raises(SystemExit, match="no-such-rev"):
        sbs.resolve("no-such-rev", tmp_path)


def _commit(repo, value: float, msg: str) -> str:
    """A repository whose bench.run_all --child writes one figure, ``value`` ms."""
    (repo / "bench").mkdir(exist_ok=True)
    (repo / "bench" / "__init__.py").write_text("")
    (repo / "bench" / "run_all.py").write_text(
        textwrap.dedent(f"""
        import json, sys
        args = sys.argv[1:]
        out = args[args.index("--out") + 1]
        with open(out, "w") as f:
            f.write(json.dumps({{"name": "tiny/step_ms", "value": {value}, "unit": "ms"}}))
    """)
    )
    git = ["git", "-C", str(repo), "-c", "user.email=t@t", "-c", "user.name=t"]
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-qm", msg], check=True)
    return subprocess.run(
        [*git, "rev-parse", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()


def test_a_side_by_side_run_measures_both_trees(tmp_path, monkeypatch):
    repo = tmp_path / "repo"
    repo.mkdir()
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    base = _commit(repo, 40.0, "slow")
    _commit(repo, 10.0, "fast")  # the working tree
    monkeypatch.setattr(sbs.tempfile, "gettempdir", lambda: str(tmp_path))
    res = sbs.run(["tiny"], base[:8], 2, {}, 60.0, log=lambda m: None, root=repo)
    assert res["modules"]["tiny"]["errors"] == []
    rows = res["modules"]["tiny"]["rows"]
    assert rows == [
        {"name": "tiny/step_ms", "unit": "ms", "base": 40.0, "new": 10.0, "better": 4.0}
    ]
    assert (tmp_path / f"ddfg-bench-{base[:12]}" / "bench" / "run_all.py").is_file()
    text = sbs.render(res, {"cpu": "test", "cores": "2"})
    assert "| `tiny/step_ms` | 40.0 | 10.0 | ms | 4.00 |" in text
