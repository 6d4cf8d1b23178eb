"""``ddfg sweep``: a grid of runs, at most K at once, resumable (finished runs skipped,
unfinished ones resumed), a bad key named before anything starts."""

from __future__ import annotations

import pytest
import yaml

from ddfg import config as C
from ddfg.records import read_jsonl
from launch.sweep import _command, load_sweep, run_state, run_sweep
from tests.algos.helpers import MATRIX_RUN


def sweep_file(tmp_path, steps: int, **extra) -> str:
    data = {
        "name": "tiny",
        "base": [*MATRIX_RUN, f"run.total_env_steps={steps}", "eval.every_env_steps=100"],
        "axes": {"algo": {"vdn": ["algo.name=vdn"], "qmix": ["algo.name=qmix"]}},
        "seeds": [0],
        "max_parallel": 2,
        **extra,
    }
    path = tmp_path / f"sweep{steps}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def test_a_sweep_runs_its_grid_then_skips_and_resumes(tmp_path, capsys):
    out = tmp_path / "runs"
    sweep = load_sweep(sweep_file(tmp_path, 200), out)
    assert [r.name for r in sweep.runs] == ["vdn-s0", "qmix-s0"]
    assert run_sweep(sweep, poll_s=0.2) == {"vdn-s0": "done", "qmix-s0": "done"}
    for name, algo in (("vdn-s0", "vdn"), ("qmix-s0", "qmix")):
        assert run_state(out / name, 200) == "done"
        stored = yaml.safe_load((out / name / "config.yaml").read_text())
        assert stored["algo"]["name"] == algo and stored["run"]["seed"] == 0
        assert read_jsonl(out / name / "metrics.jsonl")[-1]["env_steps"] >= 200
    # again: nothing to do
    assert run_sweep(sweep, poll_s=0.2) == {"vdn-s0": "skipped", "qmix-s0": "skipped"}
    # a larger budget: both are unfinished now, and resume (not start over)
    longer = load_sweep(sweep_file(tmp_path, 400), out)
    assert run_state(out / "vdn-s0", longer.runs[0].total_env_steps) == "unfinished"
    capsys.readouterr()
    assert run_sweep(longer, max_parallel=1, poll_s=0.2) == {"vdn-s0": "done", "qmix-s0": "done"}
    assert "vdn-s0 resumed" in capsys.readouterr().out
    lines = read_jsonl(out / "vdn-s0" / "metrics.jsonl")
    assert lines[-1]["env_steps"] >= 400
    assert min(r["env_steps"] for r in lines if "loss_q" in r) < 200  # the old lines kept


def test_a_bad_sweep_is_named_before_anything_starts(tmp_path):
    path = sweep_file(tmp_path, 200, axes={"algo": {"x": ["algo.nmae=vdn"]}})
    with pytest.raises(C.ConfigError, match="unknown config key 'algo.nmae'"):
        load_sweep(path, tmp_path / "runs")
    assert not (tmp_path / "runs").exists()
    with pytest.raises(C.ConfigError, match="unknown keys"):
        load_sweep(sweep_file(tmp_path, 200, seed=[1]), tmp_path / "runs")


@pytest.mark.parametrize("name", ["hopp-small", "hopp-paper", "hopp-small-codes-rules"])
def test_the_example_sweeps_load(name):
    sweep = load_sweep(C.CONFIG_DIR / "sweeps" / f"{name}.yaml")
    assert len({r.name for r in sweep.runs}) == len(sweep.runs) >= 12
    assert all(r.total_env_steps >= 500_000 for r in sweep.runs)


@pytest.mark.timeout(120)
def test_sigterm_stops_the_sweep_and_its_runs_which_resume(tmp_path):
    # a sweep in the background has SIGINT ignored: SIGTERM is how it is stopped, and it
    # must not leave its runs going on without it (or kill them without a checkpoint)
    import contextlib
    import os
    import signal
    import subprocess
    import sys

    from launch.lifecycle import descendants
    from tests.protocol.helpers import wait_until

    out = tmp_path / "runs"
    path = sweep_file(tmp_path, 10_000_000, max_parallel=1)
    log = open(tmp_path / "sweep.log", "w")
    p = subprocess.Popen(
        [sys.executable, "-m", "launch.cli", "sweep", "--config", path, "--out", str(out)],
        cwd=C.CONFIG_DIR.parents[1],
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    metrics = out / "vdn-s0" / "metrics.jsonl"
    kids: set[int] = set()
    try:
        assert wait_until(
            lambda: metrics.exists() and any("loss_q" in r for r in read_jsonl(metrics)), 60
        ), (tmp_path / "sweep.log").read_text()
        kids = set(descendants(p.pid))
        assert kids
        os.kill(p.pid, signal.SIGTERM)
        code = p.wait(timeout=60)
    finally:
        left = kids | set(descendants(p.pid))  # (before the kill: orphans are no one's)
        p.kill()
        log.close()
        for k in left:  # a sweep that failed this must not leak its runs
            with contextlib.suppress(ProcessLookupError):
                os.kill(k, signal.SIGKILL)
    assert code == 130, (tmp_path / "sweep.log").read_text()
    gone = lambda: not any(os.path.exists(f"/proc/{k}") for k in kids)  # noqa: E731
    assert wait_until(gone, 10), kids  # no run outlives its sweep
    assert (out / "vdn-s0" / "checkpoints" / "latest.pt").exists()
    assert read_jsonl(metrics)[-1].get("final")  # stopped cleanly, not killed
    assert run_state(out / "vdn-s0", 10_000_000) == "unfinished"
    assert not (out / "qmix-s0").exists()  # the sweep did not go on to the next run


def test_the_codes_rules_grid_trains_ddfg_from_the_codes_rules_config(tmp_path):
    # its DDFG label brings recipes/codes-rules.yaml (the recipe experiments/log.md
    # reports); the baselines start from the defaults on the same env rules
    sweep = load_sweep(C.CONFIG_DIR / "sweeps" / "hopp-small-codes-rules.yaml", tmp_path)
    recipe = str(C.CONFIG_DIR / "recipes" / "codes-rules.yaml")
    run = next(r for r in sweep.runs if r.name.startswith("ddfg-"))
    assert run.config is not None and run.config.endswith("codes-rules.yaml")
    cfg = C.load_config(run.config, run.overrides)
    assert cfg.algo == C.load_config(recipe, run.overrides).algo
    assert cfg.algo.explore_bias_std == 3.0 and cfg.algo.td_over_late_weight == 3.0
    assert cfg.run.total_env_steps == 500_000  # base overrides come after the file
    cmd = _command(sweep, run, 0, resume=False)
    assert cmd[cmd.index("--config") + 1] == run.config
    vdn = next(r for r in sweep.runs if r.name.startswith("vdn-"))
    assert vdn.config is None and "--config" not in _command(sweep, vdn, 1, resume=False)
    base = C.load_config(None, vdn.overrides)
    assert base.env == cfg.env and base.env.catch_neighbourhood == 4
    assert base.algo.explore_bias_std == 0.0


def test_a_label_config_replaces_the_sweeps_and_two_in_one_run_are_refused(tmp_path):
    (tmp_path / "a.yaml").write_text("algo:\n  gamma: 0.9\n")
    (tmp_path / "b.yaml").write_text("algo:\n  gamma: 0.8\n")
    axes = {"algo": {"vdn": ["algo.name=vdn"], "qa": {"config": "a.yaml", "overrides": []}}}
    sweep = load_sweep(sweep_file(tmp_path, 200, config="b.yaml", axes=axes), tmp_path / "r")
    gammas = {r.name: C.load_config(r.config, r.overrides).algo.gamma for r in sweep.runs}
    assert gammas == {"vdn-s0": 0.8, "qa-s0": 0.9}
    two = {**axes, "other": {"x": {"config": "b.yaml"}}}
    with pytest.raises(C.ConfigError, match="qa, x each bring a config file"):
        load_sweep(sweep_file(tmp_path, 200, axes=two), tmp_path / "r")
    missing = {"algo": {"qa": {"config": "nope.yaml"}}}
    with pytest.raises(C.ConfigError, match="config file not found: nope.yaml"):
        load_sweep(sweep_file(tmp_path, 200, axes=missing), tmp_path / "r")
    typo = {"algo": {"qa": {"confg": "a.yaml"}}}
    with pytest.raises(C.ConfigError, match=r"axes.algo.qa has unknown keys \['confg'\]"):
        load_sweep(sweep_file(tmp_path, 200, axes=typo), tmp_path / "r")
