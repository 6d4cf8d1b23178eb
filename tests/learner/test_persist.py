"""``replay.persist`` in the learner's loop: a resumed loop holds the replay it had, the
checkpoint holds none; damaged state is named in /metrics and the run goes on; a full disk
stops a real run in one line with its last good checkpoint."""

from __future__ import annotations

import subprocess
import sys

import pytest

from ddfg import config as C
from ddfg.envs.registry import env_spec, make_batch_env
from ddfg.rollout import ActorWorker
from learner import checkpoint as ckpt
from learner import state as st
from learner.loop import LearnerLoop
from learner.metrics import LearnerMetrics
from tests.service.helpers import ROOT, TINY

DAMAGED = "ddfg_state_damaged_total"


def config(tmp_path, *extra: str) -> C.Config:
    return C.load_config(
        None,
        [
            *TINY,
            "run.mode=local",
            f"run.dir={tmp_path / 'run'}",
            "run.id=persist",
            "replay.q_episodes=20",
            "replay.persist=true",
            "eval.episodes=1",
            *extra,
        ],
    )


def loop_with(cfg, resume: bool, episodes: int = 0, seed: int = 0):
    metrics = LearnerMetrics()
    loop = LearnerLoop(cfg, env_spec(cfg), resume=resume, metrics=metrics)
    metrics.register_replay(loop)
    worker = ActorWorker(make_batch_env(cfg.env, 4, seed), loop.learner.algo.make_policy())
    n = 0
    while n < episodes:
        for ep in worker.step():
            if n < episodes:
                loop.learner.insert(ep)
                n += 1
    return loop, metrics


def status(loop) -> dict:
    return st.replay_status(loop.learner.q_replay, loop.store)


@pytest.mark.parametrize(
    ("mode", "persist", "on"),
    [("local", "auto", False), ("processes", "auto", True), ("ray", "auto", True),
     ("local", True, True), ("processes", False, False)],
)  # fmt: skip
def test_persist_auto_is_on_in_every_mode_but_local(mode, persist, on):
    cfg = C.load_config(None, [f"run.mode={mode}", f"replay.persist={str(persist).lower()}"])
    assert st.persist_on(cfg) is on


def test_a_resumed_loop_holds_the_replay_and_the_checkpoint_none(tmp_path):
    cfg = config(tmp_path, "checkpoint.keep_q_buffer=true")  # (persist wins: no Q replay)
    loop, _ = loop_with(cfg, resume=False, episodes=30)
    loop.save()
    saved = ckpt.load(loop.ckpt_path)
    assert "q_buffer" not in saved["learner"]
    for _ in range(3):  # episodes after the checkpoint are on disk too
        loop.learner.insert(_episode(cfg))
    before = status(loop)
    assert before == {**before, "replay_episodes": 20, "replay_first_id": 13}
    assert before["replay_last_id"] == 32
    loop.close()
    assert (tmp_path / "run" / "replay").is_dir()

    back, metrics = loop_with(cfg, resume=True)
    assert status(back)["replay_last_id"] == 32 and status(back)["replay_episodes"] == 20
    assert status(back)["replay_first_id"] == 13
    assert back.learner.q_replay.r_count == loop.learner.q_replay.r_count
    # and the finished run, resumed again, reloads the same replay
    back.close()
    again, _ = loop_with(cfg, resume=True)
    assert status(again)["replay_last_id"] == 32
    assert metrics.registry.get_sample_value("ddfg_replay_last_id") == 32
    assert metrics.registry.get_sample_value("ddfg_replay_store_episodes") >= 20
    again.close()


def _episode(cfg):
    worker = ActorWorker(make_batch_env(cfg.env, 1, 7), _policy(cfg))
    while True:
        for ep in worker.step():
            return ep


def _policy(cfg):
    from ddfg.algos import build

    return build(cfg, env_spec(cfg)).make_policy()


def test_persist_off_keeps_the_q_replay_in_the_checkpoint_as_before(tmp_path):
    cfg = config(tmp_path, "replay.persist=false", "checkpoint.keep_q_buffer=true")
    loop, _ = loop_with(cfg, resume=False, episodes=5)
    assert loop.store is None
    loop.close()
    assert ckpt.load(loop.ckpt_path)["learner"]["q_buffer"]["size"] == 5
    assert not (tmp_path / "run" / "replay").exists()
    back, _ = loop_with(cfg, resume=True)
    assert status(back)["replay_episodes"] == 5
    back.close()


def test_a_flipped_byte_in_latest_uses_previous_and_is_counted(tmp_path):
    cfg = config(tmp_path)
    loop, _ = loop_with(cfg, resume=False, episodes=4)
    loop.save()
    loop.learner.insert(_episode(cfg))
    loop.close()  # latest.pt: 5 episodes, previous.pt: 4
    latest = loop.ckpt_path
    data = bytearray(latest.read_bytes())
    data[len(data) // 2] ^= 0x01
    latest.write_bytes(data)

    back, metrics = loop_with(cfg, resume=True)
    assert back.resumed_from == ckpt.previous_path(latest)
    assert back.learner.episodes == 4  # the previous checkpoint's counters
    assert status(back)["replay_last_id"] == 4  # the replay on disk: all 5
    assert metrics.registry.get_sample_value(DAMAGED, {"what": "checkpoint_corrupt"}) == 1
    back.close()


def test_torn_and_corrupt_segments_are_counted_and_the_run_goes_on(tmp_path):
    cfg = config(tmp_path)
    loop, _ = loop_with(cfg, resume=False, episodes=12)  # segments of 2 (q_episodes=20)
    loop.close()
    segs = sorted((tmp_path / "run" / "replay").glob("seg-*.rpl"))
    data = bytearray(segs[1].read_bytes())
    data[-100] ^= 0x01
    segs[1].write_bytes(data)
    with open(segs[-1], "r+b") as f:
        f.truncate(segs[-1].stat().st_size - 1)

    back, metrics = loop_with(cfg, resume=True)
    get = metrics.registry.get_sample_value
    assert get(DAMAGED, {"what": "replay_segment_corrupt"}) == 1
    assert get(DAMAGED, {"what": "replay_segment_torn"}) == 1
    assert status(back)["replay_episodes"] == 12 - 2 - 1
    assert status(back)["replay_last_id"] == 10
    back.learner.insert(_episode(cfg))  # and it goes on with the next id
    assert status(back)["replay_last_id"] == 11
    back.close()


@pytest.mark.slow
@pytest.mark.timeout(120)
@pytest.mark.parametrize(
    ("small_tmpfs", "every_s", "fails"),
    [(2048, 1, "/run/"), (700, 100000, "/run/replay/seg-")],
    ids=["checkpoint-or-segment", "segment"],
    indirect=["small_tmpfs"],
)
def test_a_full_disk_stops_the_run_in_one_line_with_its_last_good_checkpoint(
    small_tmpfs, every_s, fails
):
    run_dir = small_tmpfs / "run"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "launch.cli",
            "train",
            *TINY,
            "run.mode=local",
            "metrics.port=0",  # not the default's 9100: another test may hold it
            f"run.dir={run_dir}",
            "run.total_env_steps=10000000",
            "replay.persist=true",
            f"checkpoint.every_s={every_s}",
            "eval.every_env_steps=100000000",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=110,
    )
    assert r.returncode == 1, (r.stdout, r.stderr)
    # one line says it (then the run's usual summary), no traceback
    errors = [x for x in r.stderr.splitlines() if "error" in x.lower()]
    assert len(errors) == 1 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.startswith("ddfg: error: disk full: could not write "), r.stderr
    assert "its last good checkpoint is" in errors[0]
    assert fails in errors[0].split(" (")[0], errors[0]
    good = errors[0].rsplit(" ", 1)[1]
    state = ckpt.load(good)  # loads, digest and all
    assert state["learner"]["counters"]["episodes"] > 0 or every_s > 1000  # (step 0's)
    assert any(p.name.startswith("seg-") for p in (run_dir / "replay").iterdir())
