"""experiments.probes.q_bias, reckless_probe, catch_stats and diagnose_catch (the greedy
episodes of experiments.probes.common): Q_tot against the greedy return that followed it,
the failed catches split by whether a capture was possible, and where the return goes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ddfg import config as C
from experiments.probes import catch_stats, diagnose_catch, q_bias, reckless_probe
from launch.local import train_local
from tests.algos.helpers import LOCAL_HOPP

ROOT = Path(__file__).resolve().parents[2]


def test_discounted_matches_the_sum_written_out():
    rng = np.random.default_rng(0)
    r = rng.normal(size=(3, 7))
    r[1, 4:] = 0.0  # an episode that ended: zeros after it
    g = q_bias.discounted(r, 0.9)
    for e in range(3):
        for t in range(7):
            assert g[e, t] == pytest.approx(sum(0.9 ** (k - t) * r[e, k] for k in range(t, 7)))


def test_reward_scale_is_one_over_the_running_std():
    r = np.array([0.0, 10.0, -1.0, 0.0, 0.0])
    n, mean = len(r), r.mean()
    stored = {"r_count": n, "r_mean": mean, "r_m2": float(((r - mean) ** 2).sum())}
    assert q_bias.reward_scale(stored) == pytest.approx(1.0 / r.std(ddof=1))
    assert q_bias.reward_scale({}) == 1.0  # no replay in the checkpoint: raw rewards


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("probes") / "run"
    keys = [*LOCAL_HOPP, f"run.dir={run}", "run.total_env_steps=300", "env.penalty=-1"]
    train_local(C.load_config(None, [*keys, "checkpoint.keep_q_buffer=true"]))
    return run / "checkpoints" / "latest.pt"


def test_q_bias_runs_as_a_module_from_the_repo_root(ckpt):
    cmd = [sys.executable, "-m", "experiments.probes.q_bias", str(ckpt), "--episodes", "3"]
    p = subprocess.run(
        [*cmd, "--horizon", "5"], capture_output=True, text=True, timeout=300, cwd=ROOT
    )
    assert p.returncode == 0, p.stderr[-2000:]
    bias = json.loads(p.stdout.strip().splitlines()[-1])
    assert bias["overestimation"] == pytest.approx(
        bias["q_tot_mean"] - bias["return_to_go_mean"], abs=2e-3
    )
    assert bias["reward_scale"] > 0


def test_the_reckless_split_adds_up(ckpt):
    probe = reckless_probe.reckless(str(ckpt), episodes=3)
    per = probe["per_episode"]
    failed = sum(probe["failed_by_catchers"].values())
    assert failed == pytest.approx(per["coordination_miss"] + per["lone_or_short"], abs=0.02)


def test_catch_stats_counts_add_up_to_the_return(ckpt):
    s = catch_stats.catch_stats(str(ckpt), episodes=3)
    assert s["return"] == pytest.approx(10 * s["captures"] - s["failed_catches"], abs=0.02)
    assert 0 < s["length"] <= 200 and s["catch_actions_per_step"] >= 0


def test_diagnose_catch_reads_a_checkpoint(ckpt):
    d = diagnose_catch.diagnose(str(ckpt), episodes=3)
    assert d["greedy_catches"] <= d["situations"] and d["q_prefers_joint_catch"] <= d["situations"]
    assert (d["mean_gap"] is None) == (d["situations"] == 0)
