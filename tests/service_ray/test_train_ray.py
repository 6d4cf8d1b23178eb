"""``ddfg train run.mode=ray`` end to end, against ``ray start --head`` and a local
``ray.init()``: the run finishes, both actors' episodes reach the learner, a killed actor is
restarted by Ray (``ddfg_actors_alive`` recovers), Ctrl-C stops everything, and nothing we
started (Ray actors, a local Ray, ports) outlives the run.

Ray runs in a private environment (``raytools.RayEnv``): its own temp dir and auth token,
loopback-only node addresses, free ports; its processes are found by a marker in their
environment and ended by pid (``ray stop`` would end every Ray on the machine)."""

from __future__ import annotations

import os
import signal
import time

import pytest

pytest.importorskip("ray", reason="ray is not installed (pip install -e '.[ray]')")

from ddfg.records import read_jsonl  # noqa: E402
from tests.service_ray.raytools import (  # noqa: E402
    TINY,
    Observer,
    RayEnv,
    RayHead,
    free_port,
    listening,
    scrape,
    start_train,
    stop_proc,
    wait_until,
)

# one Ray cluster on the machine at a time, whatever the pytest-xdist workers
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]

BOTH = {"actor/0", "actor/1"}


@pytest.fixture(scope="module")
def head():
    renv = RayEnv()
    try:
        h = RayHead(renv, num_cpus=2)
        yield h
    finally:
        renv.close()


def _check_finished_run(run_dir, budget: int) -> list[dict]:
    lines = read_jsonl(run_dir / "metrics.jsonl")
    assert lines[-1]["env_steps"] >= budget
    assert any(r.get("updates", 0) > 0 for r in lines)
    assert sum("test_return_mean" in r for r in lines) >= 2
    assert (run_dir / "checkpoints" / "latest.pt").exists()
    return lines


def _check_both_actors(obs: Observer, lines: list[dict], log) -> None:
    """Episodes came from both actors (seen on ``ddfg/{run}/episodes/*``) and reached the
    learner."""
    got = obs.episode_counts()
    assert set(got) == BOTH and min(got.values()) >= 2, (got, log.read_text()[-3000:])
    assert lines[-1]["episodes"] >= 4


def _run_to_end(renv: RayEnv, args: list[str], tmp_path, run: str, zport: int):
    log = tmp_path / "train.log"
    proc = start_train(renv, args, log)
    obs = None
    try:
        obs = Observer(run, zport, proc, log)
        rc = proc.wait(timeout=150)
    finally:
        if obs is not None:
            obs.close()
        stop_proc(proc)
    assert rc == 0, log.read_text()[-5000:]
    return obs, log


@pytest.mark.timeout(200)
def test_train_on_a_ray_head_finishes_and_leaves_the_cluster_clean(head, tmp_path):
    run, zport, budget = "rayhead", free_port(), 1500
    args = [
        "--ray-address",
        head.address,
        "run.mode=ray",
        *TINY,
        f"run.id={run}",
        f"run.dir={tmp_path / 'run'}",
        f"run.total_env_steps={budget}",
        "metrics.port=0",
        f"transport.listen=tcp/127.0.0.1:{zport}",
    ]
    t0 = time.monotonic()
    obs, log = _run_to_end(head.renv, args, tmp_path, run, zport)
    print(f"ray head run: {time.monotonic() - t0:.1f}s")
    lines = _check_finished_run(tmp_path / "run", budget)
    _check_both_actors(obs, lines, log)
    # our actors are gone, the learner's port is free, and the cluster still runs
    assert wait_until(lambda: not head.renv.actor_pids(), 15), head.renv.actor_pids()
    assert not listening(zport)
    assert head.alive()


@pytest.mark.timeout(200)
def test_killed_actor_restarts_and_ctrl_c_stops_the_run(head, tmp_path):
    run, zport, mport = "rayrestart", free_port(), free_port()
    args = [
        "--ray-address",
        head.address,
        "run.mode=ray",
        *TINY,
        f"run.id={run}",
        f"run.dir={tmp_path / 'run'}",
        "run.total_env_steps=10000000",
        f"metrics.port={mport}",
        f"transport.listen=tcp/127.0.0.1:{zport}",
    ]
    log = tmp_path / "train.log"
    proc = start_train(head.renv, args, log)
    obs = None
    try:
        obs = Observer(run, zport, proc, log)
        assert wait_until(lambda: set(obs.episode_counts()) == BOTH, 90), log.read_text()
        assert wait_until(lambda: scrape(mport, "ddfg_actors_alive") == 2, 20)
        before = head.renv.actor_pids()
        assert len(before) == 2, before
        t_kill = time.monotonic()
        os.kill(before[0], signal.SIGKILL)
        lowest = [2.0]

        def recovered() -> bool:
            v = scrape(mport, "ddfg_actors_alive")
            if v is not None:
                lowest[0] = min(lowest[0], v)
            return v == 2 and lowest[0] < 2

        assert wait_until(recovered, 90), (lowest, obs.events(), log.read_text()[-3000:])
        print(f"actor back after {time.monotonic() - t_kill:.1f}s")

        def since_kill() -> list[tuple[str, bool]]:
            return [(k, alive) for t, k, alive in obs.events() if t >= t_kill]

        def same_id_back() -> bool:
            # our own subscriber may hear the token after the learner's gauge moved
            ev = since_kill()
            gone = [k for k, alive in ev if not alive and k.startswith("actor/")]
            return bool(gone) and (gone[0], True) in ev[ev.index((gone[0], False)) :]

        assert wait_until(same_id_back, 20), since_kill()
        after = head.renv.actor_pids()
        assert len(after) == 2 and before[0] not in after, (before, after)
        # training goes on, with episodes from both actors
        steps0, n_ep = scrape(mport, "ddfg_env_steps_total") or 0, obs.episode_counts()
        progressed = wait_until(
            lambda: (
                (scrape(mport, "ddfg_env_steps_total") or 0) >= steps0 + 200
                and all(obs.episode_counts().get(a, 0) > n_ep.get(a, 0) + 1 for a in BOTH)
            ),
            20,
        )

        # Ctrl-C: the whole foreground group gets SIGINT
        os.killpg(proc.pid, signal.SIGINT)
        rc = proc.wait(timeout=60)
    finally:
        if obs is not None:
            obs.close()
        stop_proc(proc)
    assert rc == 130, log.read_text()[-5000:]
    assert (tmp_path / "run" / "checkpoints" / "latest.pt").exists()
    assert wait_until(lambda: not head.renv.actor_pids(), 15), head.renv.actor_pids()
    assert not listening(zport) and not listening(mport)
    assert head.alive()
    # the flow control must not stall after a restart (survivor ahead, newcomer at zero)
    assert progressed, "training stalled after the actor restart"


@pytest.mark.timeout(200)
def test_train_on_a_local_ray_instance_and_shut_it_down(tmp_path):
    renv = RayEnv()  # no cluster recorded in its temp dir: train_ray starts a local one
    try:
        run, zport, budget = "raylocal", free_port(), 1500
        args = [
            "run.mode=ray",
            *TINY,
            f"run.id={run}",
            f"run.dir={tmp_path / 'run'}",
            f"run.total_env_steps={budget}",
            "metrics.port=0",
            f"transport.listen=tcp/127.0.0.1:{zport}",
            # the actors ask for a custom resource: the local instance must offer it, else
            # they never start and the run does not end
            "run.actor_resources={ddfg_actor_node: 1}",
        ]
        t0 = time.monotonic()
        obs, log = _run_to_end(renv, args, tmp_path, run, zport)
        print(f"local ray run: {time.monotonic() - t0:.1f}s")
        assert "Started a local Ray instance" in log.read_text()
        lines = _check_finished_run(tmp_path / "run", budget)
        _check_both_actors(obs, lines, log)
        # the local instance is shut down with the run: no process of it is left
        assert wait_until(lambda: not renv.pids(), 20), renv.pids()
        assert not listening(zport)
    finally:
        renv.close()


@pytest.mark.timeout(200)
def test_a_sigkilled_driver_takes_its_actors_but_not_the_cluster(head, tmp_path):
    """The learner lives in the driver: SIGKILL it (no finally, no atexit) and Ray ends the
    actors it owned (they are not detached) within seconds; the cluster stays up."""
    run, zport = "raydriverkill", free_port()
    args = [
        "--ray-address",
        head.address,
        "run.mode=ray",
        *TINY,
        f"run.id={run}",
        f"run.dir={tmp_path / 'run'}",
        "run.total_env_steps=10000000",
        "metrics.port=0",
        f"transport.listen=tcp/127.0.0.1:{zport}",
    ]
    log = tmp_path / "train.log"
    proc = start_train(head.renv, args, log)
    obs = None
    try:
        obs = Observer(run, zport, proc, log)
        assert wait_until(lambda: set(obs.episode_counts()) == BOTH, 90), log.read_text()
        actors = head.renv.actor_pids()
        assert len(actors) == 2, actors
        obs.close()
        obs = None
        t0 = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        assert wait_until(lambda: not head.renv.actor_pids(), 10), head.renv.actor_pids()
        print(f"actors gone {time.monotonic() - t0:.1f}s after the driver's SIGKILL")
    finally:
        if obs is not None:
            obs.close()
        stop_proc(proc)
    assert not listening(zport)
    assert head.alive()


@pytest.mark.timeout(200)
def test_a_sigkilled_driver_takes_the_local_ray_instance_it_started(tmp_path):
    """SIGKILL a driver that started its own local Ray: nothing of that instance, nor of
    the run, is alive 10 s later."""
    renv = RayEnv()
    try:
        run, zport = "raylocalkill", free_port()
        args = [
            "run.mode=ray",
            *TINY,
            f"run.id={run}",
            f"run.dir={tmp_path / 'run'}",
            "run.total_env_steps=10000000",
            "metrics.port=0",
            f"transport.listen=tcp/127.0.0.1:{zport}",
        ]
        log = tmp_path / "train.log"
        proc = start_train(renv, args, log)
        obs = None
        try:
            obs = Observer(run, zport, proc, log)
            assert wait_until(lambda: set(obs.episode_counts()) == BOTH, 120), log.read_text()
            obs.close()
            obs = None
            assert renv.pids()
            t0 = time.monotonic()
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
            # Ray ends gcs and raylet; its agents would linger about a minute: our reaper
            # (started beside the local instance) ends them
            gone = wait_until(lambda: not renv.pids(), 10)
            print(f"local ray gone={gone} {time.monotonic() - t0:.1f}s after SIGKILL")
            assert gone, renv.pids()
        finally:
            if obs is not None:
                obs.close()
            stop_proc(proc)
        assert not listening(zport)
    finally:
        renv.close()
