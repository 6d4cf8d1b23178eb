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
    assert vdn[5].strip() == "0.0" and vdn[6].strip() != "-"  # one seed: no spread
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


def fake_battle(root, name, algo, won, graph=None, map_name="3s5z", every=20_000):
    d = root / name
    d.mkdir()
    a = {"name": algo, **({"graph_policy": graph} if graph else {})}
    cfg = {"env": {"name": "smax", "kwargs": {"map_name": map_name}}, "algo": a}
    (d / "config.yaml").write_text(yaml.safe_dump(cfg))
    with open(d / "metrics.jsonl", "w") as f:
        for i, w in enumerate(won):
            rec = {"env_steps": i * every, "wall_time": i, "test_battle_won_mean": w}
            rec["test_return_mean"] = 100.0  # never the battle table's statistic
            if graph and i:
                # the graph drifts from half order 2 to all order 2; entropy falls 2 -> 1
                o2 = 0.5 + 0.5 * i / (len(won) - 1)
                rec |= {"factor_order_1": 1 - o2, "factor_order_2": o2, "factor_order_3": 0.0}
                rec["graph_entropy"] = 2.0 - i / (len(won) - 1)
            f.write(json.dumps(rec) + "\n")
    return d


def test_battle_runs_get_a_win_rate_table_against_the_papers_smac_runs(tmp_path):
    from ddfg.analysis.compare import last_share_mean, load_paper

    runs = [
        fake_battle(tmp_path, "l0", "ddfg", [0.0] * 30 + [0.8] * 21, graph="learned"),
        fake_battle(tmp_path, "u0", "ddfg", [0.0] * 40 + [0.6] * 11, graph="random"),
        fake_battle(tmp_path, "q0", "qmix", [0.0] * 45 + [0.9] * 6),
        fake_battle(tmp_path, "q1", "qmix", [0.0] * 51, map_name="5m_vs_6m"),
        fake_run(tmp_path, "h0", "ddfg", -1.0, [0.0] * 100),
    ]
    assert run_key(runs[0]) == ("smax:3s5z", "ddfg (learned graph)")
    assert run_key(runs[1]) == ("smax:3s5z", "ddfg (uniform graph)")
    assert run_key(runs[3]) == ("smax:5m_vs_6m", "qmix")
    md = report(runs, tmp_path / "out")
    assert "SMAX (JaxMARL) is not SMAC" in md
    rows = {
        tuple(c.strip() for c in line.split("|")[1:3]): line.split("|")
        for line in md.splitlines()
        if line.startswith("| ") and line.count("|") == 10
    }
    assert ("p=-1_r=0", "ddfg") in rows  # the HO-PP table is still there
    learned = rows[("3s5z", "ddfg (learned graph)")]
    # 51 evaluations to 1000k: the last 5% are the last 3 (0.80); first > 0.5 at 600k
    assert learned[4].strip() == "1000k" and learned[5].strip() == "0.80"
    assert learned[8].strip() == "600k"
    paper = load_paper("3s5z", "ddfg", env="smac")
    clipped = [[(s, v) for s, v in c if s <= 1_000_000] for c in paper.values()]
    mean = sum(last_share_mean(c) for c in clipped) / len(clipped)
    assert learned[6].strip().startswith(f"{mean:.2f} ± ") and learned[7].strip() == "5"
    # the paper's uniform-graph arm is its DDFG too; QMIX against its QMIX
    assert rows[("3s5z", "ddfg (uniform graph)")][5].strip() == "0.60"
    assert rows[("3s5z", "qmix")][8].strip() == "900k"
    assert rows[("5m_vs_6m", "qmix")][8].strip() == "never"
    # DDFG's graph over training, both arms: a tenth, half and all of the budget
    graph = [line.split("|") for line in md.splitlines() if line.count("|") == 9][2:]
    at_end = [
        g for g in graph if g[2].strip() == "ddfg (learned graph)" and g[3].strip() == "1000k"
    ]
    assert at_end and at_end[0][5].strip() == "1.000" and at_end[0][7].strip() == "1.000"
    assert {g[3].strip() for g in graph} == {"100k", "500k", "1000k"}
    for f in ("report_smax_3s5z.png", "report_smax_5m_vs_6m.png", "report_smax_3s5z_graph.png"):
        assert (tmp_path / "out" / f).stat().st_size > 10_000


def test_the_codes_rules_are_their_own_setting_against_the_same_papers_runs(tmp_path):
    stated = fake_run(tmp_path, "s0", "ddfg", -1.0, [0.0] * 80 + [40.0] * 20)
    codes = fake_run(tmp_path, "c0", "ddfg", -1.0, [0.0] * 100)
    cfg = yaml.safe_load((codes / "config.yaml").read_text())
    cfg["env"] |= {"catch_neighbourhood": 4, "mask_occupied": False}
    (codes / "config.yaml").write_text(yaml.safe_dump(cfg))
    assert run_key(stated) == ("p=-1_r=0", "ddfg")
    assert run_key(codes) == ("p=-1_r=0_codes-rules", "ddfg")
    md = report([stated, codes], tmp_path / "out")
    rows = {line.split("|")[1].strip(): line.split("|") for line in md.splitlines()[2:]}
    assert (
        rows["p=-1_r=0"][5].strip() == "40.0" and rows["p=-1_r=0_codes-rules"][5].strip() == "0.0"
    )
    # both beside the paper's 4 DDFG seeds at p = -1
    assert rows["p=-1_r=0"][7].strip() == rows["p=-1_r=0_codes-rules"][7].strip() == "4"
    assert (tmp_path / "out" / "report_p=-1_r=0_codes-rules.png").exists()


def test_labels_split_one_algorithms_runs_into_arms_each_beside_the_papers(tmp_path, capsys):
    from launch.cli import main

    a = fake_run(tmp_path, "a0", "ddfg", -1.0, [0.0] * 80 + [40.0] * 20)
    b = fake_run(tmp_path, "b0", "ddfg", -1.0, [0.0] * 100)
    odd = fake_run(tmp_path, "x=1", "vdn", -1.0, [0.0] * 100)  # a dir named with "="
    assert (
        main(["report", f"ddfg (recipe)={a}", str(b), str(odd), "--out", str(tmp_path / "o")]) == 0
    )
    md = (tmp_path / "o" / "report.md").read_text()
    rows = {line.split("|")[2].strip(): line.split("|") for line in md.splitlines()[2:]}
    assert set(rows) == {"ddfg (recipe)", "ddfg", "vdn"}
    assert rows["ddfg (recipe)"][5].strip() == "40.0" and rows["ddfg"][5].strip() == "0.0"
    assert rows["ddfg (recipe)"][7].strip() == "4"  # the paper's DDFG runs beside the arm
