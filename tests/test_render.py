"""``ddfg render``: one greedy HO-PP episode of a checkpoint as a GIF, a frame per step,
with the step's factor graph and its captures and failed catches."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from ddfg import config as C
from ddfg.algos import build
from ddfg.analysis.render import draw, record_episode
from ddfg.envs.registry import env_spec, make_batch_env
from launch.local import train_local
from tests.algos.helpers import LOCAL_HOPP


def test_an_episode_is_recorded_with_its_graphs_and_its_reward_split(tmp_path):
    # (the recorded graph is the evaluation's: training's M here, not C(3, 3) x 1.0 = 1)
    keys = [*LOCAL_HOPP, "algo.n_factors=2", "env.penalty=-1.5", "eval.factor_fraction=null"]
    cfg = C.load_config(None, keys)
    algo = build(cfg, env_spec(cfg))
    frames = record_episode(make_batch_env(cfg.env, 1, 3), algo.make_policy(), seed=3)
    assert len(frames) == cfg.env.max_steps  # no prey caught by an untrained policy: 20 steps
    for f in frames:
        assert f.adjacency.shape == (3, 2) and f.adjacency.any(0).all()  # every factor has agents
        assert f.reward == pytest.approx(10 * f.captures - 1.5 * f.fails)
    out = draw(frames[:5], tmp_path / "ep.gif", grid_size=cfg.env.grid_size)
    gif = Image.open(out)
    assert gif.n_frames == 5
    with pytest.raises(ValueError, match="single HO-PP env"):
        record_episode(make_batch_env(cfg.env, 2, 0), algo.make_policy())


def test_the_render_command_draws_a_checkpoint(tmp_path):
    run = tmp_path / "run"
    train_local(C.load_config(None, [*LOCAL_HOPP, f"run.dir={run}", "run.total_env_steps=200"]))
    out = tmp_path / "ep.gif"
    cmd = [sys.executable, "-m", "launch.cli", "render", "--checkpoint"]
    cmd += [str(run / "checkpoints" / "latest.pt"), "--out", str(out)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "captures" in p.stdout and Image.open(out).n_frames >= 1
    first = np.asarray(Image.open(out).convert("RGB"))
    assert (first != first[0, 0]).any()  # something drawn
