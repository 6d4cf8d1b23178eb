"""scripts/q_bias.py and scripts/reckless_probe.py: Q_tot against the greedy return that
followed it, and the failed catches split by whether a capture was possible."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ddfg import config as C
from launch.local import train_local
from tests.algos.helpers import LOCAL_HOPP

SCRIPTS = Path(__file__).resolve().parent.parent / "scripts"
spec = importlib.util.spec_from_file_location("q_bias", SCRIPTS / "q_bias.py")
q_bias = importlib.util.module_from_spec(spec)
spec.loader.exec_module(q_bias)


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


def run_script(name: str, ckpt: Path, *extra: str) -> dict:
    cmd = [sys.executable, str(SCRIPTS / name), str(ckpt), "--episodes", "3", *extra]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_both_probes_read_a_checkpoint(tmp_path):
    run = tmp_path / "run"
    keys = [*LOCAL_HOPP, f"run.dir={run}", "run.total_env_steps=300", "env.penalty=-1"]
    train_local(C.load_config(None, [*keys, "checkpoint.keep_q_buffer=true"]))
    ckpt = run / "checkpoints" / "latest.pt"
    bias = run_script("q_bias.py", ckpt, "--horizon", "5")
    assert bias["overestimation"] == pytest.approx(
        bias["q_tot_mean"] - bias["return_to_go_mean"], abs=2e-3
    )
    assert bias["reward_scale"] > 0
    probe = run_script("reckless_probe.py", ckpt)
    per = probe["per_episode"]
    failed = sum(probe["failed_by_catchers"].values())
    assert failed == pytest.approx(per["coordination_miss"] + per["lone_or_short"], abs=0.02)
