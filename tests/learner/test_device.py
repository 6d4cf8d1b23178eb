"""``learner.device``: the learner trains where it is told (the CPU by default, a CUDA
device where there is one), always publishes CPU weights, and refuses what it cannot do
with the key named. The CUDA tests run where torch sees a GPU (``scripts/gpu_check.sh``)."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch

from ddfg import config as C
from ddfg.envs.registry import env_spec, make_batch_env
from ddfg.rollout import ActorWorker
from learner.learner import Learner
from tests.learner.test_learner import TINY

CUDA = torch.cuda.is_available()
ROOT = C.CONFIG_DIR.parents[1]


def _filled(device: str, *extra: str, episodes: int = 8) -> Learner:
    cfg = C.load_config(None, TINY + [f"learner.device={device}", *extra])
    lr = Learner(cfg, env_spec(cfg))
    worker = ActorWorker(make_batch_env(cfg.env, 8, 0), lr.algo.make_policy(), epsilon=1.0)
    while lr.episodes < episodes:
        for ep in worker.step():
            lr.insert(ep)
    return lr


def test_a_device_the_learner_cannot_use_is_named_at_load():
    with pytest.raises(C.ConfigError, match=r"learner.device='tpu'.*cpu \| cuda"):
        C.load_config(None, ["learner.device=tpu"])
    # only families whose update was written for it train on a GPU
    with pytest.raises(C.ConfigError, match="algo.name=vdn trains on cpu"):
        C.load_config(None, ["algo.name=vdn", "learner.device=cuda"])
    assert C.load_config(None, ["learner.device=cuda:1"]).learner.device == "cuda:1"
    assert C.load_config(None, []).learner.device == "cpu"


@pytest.mark.skipif(CUDA, reason="this machine has a GPU")
@pytest.mark.timeout(60)
def test_cuda_without_a_gpu_fails_in_one_line_before_any_run_dir(tmp_path):
    cfg = C.load_config(None, TINY + ["learner.device=cuda"])
    with pytest.raises(ValueError, match="learner.device=cuda: torch sees no CUDA device"):
        Learner(cfg, env_spec(cfg))
    run_dir = tmp_path / "run"
    p = subprocess.run(
        [sys.executable, "-m", "launch.cli", "train", "run.mode=local", "learner.device=cuda"]
        + [f"run.dir={run_dir}", "metrics.port=0", "run.progress=false"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=50,
    )
    assert p.returncode == 2, p.stderr
    assert "learner.device=cuda: torch sees no CUDA device" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr, p.stderr
    assert not run_dir.exists()


def test_published_weights_are_cpu_copies():
    lr = _filled("cpu")
    lr.train_round()
    w = lr.weights()
    assert all(t.device.type == "cpu" for t in w.values())
    name, t = next(iter(w.items()))
    before = lr.algo.acting_net.state_dict()[name].clone()
    t.add_(1.0)  # a copy: the training network is untouched
    torch.testing.assert_close(lr.algo.acting_net.state_dict()[name], before)


# --- where there is a GPU ------------------------------------------------------------------

cuda_only = pytest.mark.skipif(not CUDA, reason="needs a CUDA device")


@cuda_only
@pytest.mark.parametrize("overlap", ["true", "false"])
def test_a_cuda_learner_trains_as_the_cpu_one(overlap):
    """Same seed, same episodes, same replay draws: the rounds' losses and the networks
    they leave agree (float tolerance: CUDA sums in other orders)."""
    lrs = [_filled(d, f"algo.overlap_graph_update={overlap}") for d in ("cpu", "cuda")]
    assert next(lrs[1].algo.net.parameters()).device.type == "cuda"
    for _ in range(3):
        stats = [lr.train_round() for lr in lrs]
        for k in ("loss_q", "loss_v", "loss_graph", "graph_entropy"):
            assert stats[1][k] == pytest.approx(stats[0][k], rel=1e-3, abs=1e-5), k
    w_cpu, w_cuda = (lr.weights() for lr in lrs)
    assert all(t.device.type == "cpu" for t in w_cuda.values())
    for k in w_cpu:
        torch.testing.assert_close(w_cuda[k], w_cpu[k], rtol=1e-3, atol=1e-4)


@cuda_only
def test_a_cuda_learner_checkpoint_resumes_on_the_cpu(tmp_path):
    from learner import checkpoint as ckpt
    from learner.loop import CHECKPOINT_FORMAT

    lr = _filled("cuda")
    lr.train_round()
    state = {"format": CHECKPOINT_FORMAT, "learner": lr.state_dict(with_q_buffer=True)}
    ckpt.save_atomic(state, tmp_path / "c.pt")
    state = ckpt.load(tmp_path / "c.pt")["learner"]
    cpu = _filled("cpu", episodes=0)  # the same run, resumed on a machine without a GPU
    cpu.load_state_dict(state)
    for k, v in lr.weights().items():
        torch.testing.assert_close(cpu.weights()[k], v)
    cpu.pending = cpu.cfg.replay.update_every_episodes  # and it trains on from there
    assert "loss_q" in cpu.train_round()
