"""``ddfg train run.mode=local`` through the real CLI: outputs, resume, refusals."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from ddfg.records import read_jsonl

SMALL = [
    "run.mode=local",
    "run.progress=false",
    "run.envs_per_actor=8",
    "metrics.port=0",
    "eval.episodes=4",
    "checkpoint.every_s=5",
]


def ddfg(*args, check=True) -> subprocess.CompletedProcess:
    p = subprocess.run(
        [sys.executable, "-m", "launch.cli", *args], capture_output=True, text=True, timeout=600
    )
    if check and p.returncode != 0:
        raise AssertionError(f"ddfg {' '.join(args)} failed:\n{p.stdout}\n{p.stderr}")
    return p


FREQUENT = ["eval.every_env_steps=1000"]  # evaluations enough for the checks in 3k steps


@pytest.mark.slow
def test_3k_step_local_run_writes_every_output_and_resumes(tmp_path, monkeypatch):
    run = tmp_path / "run"
    offline_wandb(tmp_path, monkeypatch)
    ddfg("train", *SMALL, f"run.dir={run}", "run.total_env_steps=3000", *FREQUENT, *WANDB)
    for name in ("config.yaml", "metrics.jsonl", "checkpoints/latest.pt", "learning_curve.png"):
        assert (run / name).exists(), name
    lines = read_jsonl(run / "metrics.jsonl")
    for key in ("env_steps", "episodes", "updates", "wall_time"):
        assert key in lines[-1]
    evals = [r for r in lines if "test_return_mean" in r]
    assert len(evals) >= 3  # at 0, 1000, 2000 (and the end)
    end = lines[-1]
    assert end["env_steps"] >= 3000 and end["updates"] > 0

    # a second run into the same directory is refused, the first one untouched
    p = ddfg("train", *SMALL, f"run.dir={run}", "run.total_env_steps=3000", check=False)
    assert p.returncode != 0 and "--resume" in p.stderr

    # --resume continues the counters with a longer budget
    ddfg("train", "--resume", f"run.dir={run}", "run.total_env_steps=5000", "run.progress=false")
    more = read_jsonl(run / "metrics.jsonl")
    resumed = more[len(lines) :]
    assert resumed and resumed[0]["env_steps"] >= end["env_steps"]
    assert resumed[0]["updates"] >= end["updates"]
    assert resumed[-1]["env_steps"] >= 5000

    # TensorBoard: every scalar of metrics.jsonl, read back with tensorboard's own reader,
    # under its grouped tag at its env step (the first value of a step), none twice
    assert_tensorboard_holds_the_metrics(run, more)
    # W&B (offline): the same scalars by env steps and the config, the resumed run the same
    # W&B run, the finished run's curve and checkpoint
    assert_wandb_holds_the_metrics(run, more)

    # resuming with a setting that changes the run is refused and named
    p = ddfg("train", "--resume", f"run.dir={run}", "algo.lr_q=0.5", check=False)
    assert p.returncode != 0 and "algo.lr_q" in p.stderr

    # eval of the checkpoint through the CLI
    out = ddfg("eval", "--checkpoint", str(run / "checkpoints" / "latest.pt"), "--episodes", "2")
    assert "test_return_mean" in out.stdout


def test_corrupt_checkpoint_is_named(tmp_path):
    bad = tmp_path / "latest.pt"
    bad.write_bytes(b"not a checkpoint at all")
    p = ddfg("eval", "--checkpoint", str(bad), check=False)
    assert p.returncode != 0 and str(bad) in p.stderr and "corrupt" in p.stderr


@pytest.mark.parametrize(
    "override,named",
    [
        ("algo.lr_qq=1", "algo.lr_qq"),
        ("env.penalty=1", "env.penalty"),
        ("algo.max_order=5", "algo.max_order"),
        ("env.n_prey=200", "more entities"),
    ],
)
def test_bad_config_is_named(tmp_path, override, named):
    p = ddfg("train", *SMALL, f"run.dir={tmp_path / 'r'}", override, check=False)
    assert p.returncode == 2 and named in p.stderr
    assert not (tmp_path / "r").exists()


def test_resume_without_a_run_is_refused(tmp_path):
    p = ddfg("train", "--resume", f"run.dir={tmp_path / 'none'}", check=False)
    assert p.returncode != 0 and "no run" in p.stderr


def test_checkpoint_of_another_config_is_refused(tmp_path):
    import torch

    from ddfg import config as C
    from launch.local import check_checkpoint_config
    from learner.checkpoint import CheckpointError

    cfg = C.load_config(None, ["run.mode=local"])
    other = C.load_config(None, ["run.mode=local", "algo.max_order=2"])
    state = {"format": "ddfg-checkpoint-1", "config": other.to_dict()}
    with pytest.raises(CheckpointError, match="algo.max_order"):
        check_checkpoint_config(state, cfg, Path("x.pt"))
    del torch


@pytest.mark.slow
def test_local_run_is_the_service_and_serves_its_metrics(tmp_path):
    """Local mode runs the learner and actor services in one process: while it trains,
    /metrics shows the one actor alive (its liveliness token), its episodes and stats, and
    the learner's updates, as processes mode does."""
    from tests.protocol.helpers import free_port
    from tests.service.helpers import Scraper

    port, run = free_port(), tmp_path / "run"
    p = subprocess.Popen(
        [sys.executable, "-m", "launch.cli", "train", *SMALL, f"run.dir={run}"]
        + [f"metrics.port={port}", "run.total_env_steps=3000"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    scraper = Scraper(port, every_s=0.2)
    try:
        _, err = p.communicate(timeout=300)
    finally:
        scraper.close()
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, err

    def serving(m: dict) -> bool:
        return (
            m.get("ddfg_actors_alive") == 1
            and m.get("ddfg_actor_episodes_total{actor=0}", 0) > 0
            and m.get("ddfg_learner_updates_total", 0) > 0
        )

    assert any(serving(m) for _, m in scraper.samples), (
        f"/metrics never showed the actor and updates ({len(scraper.samples)} scrapes): "
        f"{scraper.last}"
    )
    assert read_jsonl(run / "metrics.jsonl")[-1]["env_steps"] >= 3000


def test_local_run_refuses_a_taken_metrics_port_before_making_the_run(tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        p = ddfg(
            "train", *SMALL, f"run.dir={tmp_path / 'run'}", f"metrics.port={port}", check=False
        )
    assert p.returncode != 0
    assert f"metrics.port {port}" in p.stderr
    assert not (tmp_path / "run").exists()


WANDB = ["logging.wandb=true", "logging.wandb_mode=offline"]


def offline_wandb(tmp_path: Path, monkeypatch) -> None:
    """wandb's own folders (cache, staged artifacts, settings) under the test's tmp_path;
    offline whatever the settings say, and no key."""
    for var in ("WANDB_CACHE_DIR", "WANDB_DATA_DIR", "WANDB_CONFIG_DIR", "WANDB_ARTIFACT_DIR"):
        monkeypatch.setenv(var, str(tmp_path / "wandb-home" / var.lower()))
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.delenv("WANDB_API_KEY", raising=False)


def expected_scalars(lines: list[dict]) -> dict[str, dict[int, float]]:
    """Per tag, the lines' values by env step, each step once and never going back: a
    background evaluation's line comes after a later round's and carries the counters of
    when it was due, which that tag already has."""
    from learner.loggers import scalars

    want: dict[str, dict[int, float]] = {}
    for rec in lines:
        for t, v in scalars(rec).items():
            seen = want.setdefault(t, {})
            if rec["env_steps"] > max(seen, default=-1):
                seen[rec["env_steps"]] = v
    return want


def assert_wandb_holds_the_metrics(run: Path, lines: list[dict]) -> None:
    import json

    from tests.learner import wandb_file as wf

    state = json.loads((run / "wandb" / "ddfg-run.json").read_text())
    files = sorted((run / "wandb").glob("offline-run-*/run-*.wandb"))
    assert len(files) == 2, files  # the first start and the resume
    assert all(f.name == f"run-{state['id']}.wandb" for f in files), files  # one W&B run
    got: dict[str, dict[int, float]] = {}
    for f in files:
        for row in wf.history(f):
            for k, v in row.items():
                scalar = not k.startswith("eval/learning_curve/")  # the image's fields
                if scalar and k.startswith(("train/", "eval/", "graph/", "service/")):
                    steps = got.setdefault(k, {})
                    assert row["env_steps"] not in steps, (k, "repeated step", row["env_steps"])
                    steps[row["env_steps"]] = v
    want = expected_scalars(lines)
    assert set(got) == set(want), set(got) ^ set(want)
    for t in want:
        assert got[t] == pytest.approx(want[t], rel=1e-9), t
    cfg = wf.config(files[0])
    assert cfg["run"]["dir"] == str(run) and cfg["algo"]["name"] == "ddfg", cfg.keys()
    assert cfg["transport"]["password"] is None  # what config.yaml keeps, never a secret
    # the finished (resumed) run: the learning curve and the checkpoint as a model artifact
    last = wf.records(files[-1])
    arts = [r.artifact for r in last if r.WhichOneof("record_type") == "artifact"]
    assert [(a.type, [m.path for m in a.manifest.contents]) for a in arts] == [
        ("model", ["latest.pt"])
    ]
    assert any("eval/learning_curve/path" in row for row in wf.history(files[-1]))


def assert_tensorboard_holds_the_metrics(run: Path, lines: list[dict]) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    want = expected_scalars(lines)
    evals = {r["env_steps"]: r["test_return_mean"] for r in lines if "test_return_mean" in r}
    assert want["eval/test_return_mean"] == evals  # every evaluation is there
    acc = EventAccumulator(str(run / "tensorboard"), size_guidance={"scalars": 0})
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"eval/test_return_mean", "train/loss_q", "train/updates"} <= tags, tags
    assert tags == set(want), set(want) ^ tags
    for t in tags:
        events = acc.Scalars(t)
        steps = [e.step for e in events]
        assert steps == sorted(set(steps)), (t, "a repeated or earlier step", steps)
        got = {e.step: e.value for e in events}
        assert got == pytest.approx(want[t], rel=1e-6), t  # float32 in the event files
    assert "config" in "".join(acc.Tags().get("tensors", [])), acc.Tags()
