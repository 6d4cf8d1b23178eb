"""``ddfg report``: runs grouped by algorithm and setting, the paper's statistic for ours and
the paper's at the same budget, a figure per setting."""

from __future__ import annotations

import json

import pytest
import yaml

from ddfg.analysis.report import report, run_key


def fake_run(root, name, algo, penalty, values, every=2000, env="hopp"):
    d = root / name
    d.mkdir()
    cfg = {"env": {"name": env, "penalty": penalty, "time_penalty": 0.0}, "algo": {"name": algo}}
    (d / "config.yaml").write_text(yaml.safe_dump(cfg))
    with open(d / "metrics.jsonl", "w") as f:
        for i, v in enumerate(values):
            f.write(json.dumps({"env_steps": i * every, "wall_time": i, "test_return_mean": v}))
            f.write("\n")
    return d


def test_the_report_groups_runs_and_puts_the_papers_beside_them(tmp_path):
    runs = [
        fake_run(tmp_path, "a0", "ddfg", -1.0, [0.0] * 80 + [40.0] * 20),
        fake_run(tmp_path, "a1", "ddfg", -1.0, [0.0] * 80 + [20.0] * 20),
        fake_run(tmp_path, "v0", "vdn", -1.0, [0.0] * 100),
        fake_run(tmp_path, "t0", "toy", -0.5, [5.0] * 50),
    ]
    assert run_key(runs[0]) == ("p=-1_r=0", "ddfg") and run_key(runs[3]) == ("p=-0.5_r=0", "toy")
    md = report(runs, tmp_path / "out")
    rows = {tuple(c.strip() for c in line.split("|")[1:3]): line for line in md.splitlines()[2:]}
    ddfg = rows[("p=-1_r=0", "ddfg")].split("|")
    # last 5% of 100 evaluations = the last 5: 40 and 20 -> 30 ± 10; budget 198k
    assert ddfg[3].strip() == "2" and ddfg[4].strip() == "198k" and ddfg[5].strip() == "30.0 ± 10.0"
    assert ddfg[7].strip() == "4"  # the paper's 4 distinct DDFG seeds at p=-1
    assert ddfg[8].strip() == "160k, 160k"  # both pass 10 at their 81st evaluation
    # the paper's seeds pass 10 at 149k, 111k, 287k, 289k: at our 198k budget only two
    assert ddfg[9].strip() == "149k, 111k, never, never"
    vdn = rows[("p=-1_r=0", "vdn")].split("|")
    assert vdn[5].strip() == "0.0 ± 0.0" and vdn[6].strip() != "-"
    assert rows[("p=-0.5_r=0", "toy")].split("|")[6].strip() == "-"  # the paper has no toy
    for s in ("p=-1_r=0", "p=-0.5_r=0"):
        assert (tmp_path / "out" / f"report_{s}.png").stat().st_size > 10_000
    assert (tmp_path / "out" / "report.md").read_text() == md


def test_a_directory_that_is_not_a_hopp_run_is_named(tmp_path):
    with pytest.raises(ValueError, match="no config.yaml"):
        run_key(tmp_path)
    d = fake_run(tmp_path, "m", "ddfg", -1.0, [0.0], env="matrix")
    with pytest.raises(ValueError, match="env.name='matrix'"):
        run_key(d)
