"""SIGKILL an actor mid-episode under ``ProcessLauncher`` (run.mode=processes, in-process
here so the test sees the pids): the learner keeps updating, ``ddfg_actors_alive`` drops
and recovers after the restart, and the restarted actor starts from the current weights."""

from __future__ import annotations

import os
import signal
import time

import pytest

from ddfg import config as C
from launch.local import prepare_run
from launch.processes import ProcessLauncher
from learner import checkpoint as ckpt
from tests.service.helpers import (
    TINY,
    Scraper,
    StatsWatch,
    Supervisor,
    alive,
    endpoint,
    free_port,
    kill_child,
    port_free,
    wait_until,
)

pytestmark = [pytest.mark.slow]

UPDATES = "ddfg_learner_updates_total"
ALIVE = "ddfg_actors_alive"
VERSION = "ddfg_weights_version"


@pytest.mark.timeout(150)
def test_killed_actor_is_restarted_from_the_current_weights(tmp_path):
    port, mport, run = free_port(), free_port(), "svc-restart"
    cfg = prepare_run(
        C.load_config(
            None,
            [
                *TINY,
                "run.mode=processes",
                f"run.dir={tmp_path / 'run'}",
                f"run.id={run}",
                "run.total_env_steps=1000000",
                "run.num_actors=2",
                f"transport.listen={endpoint(port)}",
                f"metrics.port={mport}",
            ],
        ),
        resume=False,
    )
    launcher = ProcessLauncher(cfg, resume=False, backoff_s=1.0)
    supervisor = None
    scraper = watch = None
    pids: set[int] = set()
    try:
        launcher.start()
        supervisor = Supervisor(launcher)
        pids |= {launcher.learner.pid, *(p.pid for p in launcher.actors.values())}
        scraper = Scraper(mport, every_s=0.1)
        watch = StatsWatch(port, run)
        assert scraper.wait_for(lambda m: m.get(ALIVE) == 2 and m.get(UPDATES, 0) > 0, 60), (
            scraper.last
        )

        # both actors are stepping (stats flow): kill actor 0 in the middle of its episodes
        assert wait_until(lambda: len(watch.of("0")) >= 1, 20)
        victim = launcher.actors[0].pid
        updates_at_kill = scraper.value(UPDATES)
        os.kill(victim, signal.SIGKILL)
        assert scraper.wait_for(lambda m: m.get(ALIVE) == 1, 10), "actors_alive did not drop"
        # restarted (after the 1 s backoff) as a new process
        assert wait_until(lambda: launcher.actors[0].pid != victim, 15)
        version_at_restart = scraper.value(VERSION)
        t_restart = time.monotonic()
        pids.add(launcher.actors[0].pid)
        assert launcher.incarnations[0] == 1 and launcher.restarts[0] == 1
        # the learner kept updating on actor 1's episodes meanwhile
        assert scraper.value(UPDATES) > updates_at_kill
        assert scraper.wait_for(lambda m: m.get(ALIVE) == 2, 40), "actors_alive did not recover"
        # the new incarnation's first stats: the weights it started from
        assert wait_until(lambda: len(watch.of("0", since=t_restart)) >= 1, 20)
        first = watch.of("0", since=t_restart)[0]
        assert first.episodes == 0  # a new process (its first report)
        assert first.weights_version >= version_at_restart, (first, version_at_restart)
        # and it streams episodes the learner trains on
        episodes_0 = scraper.value("ddfg_actor_episodes_total{actor=0}")
        updates_after = scraper.value(UPDATES)
        assert scraper.wait_for(
            lambda m: (
                m.get("ddfg_actor_episodes_total{actor=0}", 0) > episodes_0
                and m.get(UPDATES, 0) > updates_after
            ),
            30,
        )
        assert not any(
            m.weights_version < first.weights_version for m in watch.of("0", since=t_restart)
        )
    finally:
        if watch is not None:
            watch.close()
        if scraper is not None:
            scraper.close()
        if supervisor is not None:
            supervisor.close()
        launcher.stop()
        for pid in pids:
            kill_child(pid)  # no-op unless stop() failed
    assert not any(alive(p) for p in pids)
    assert ckpt.load(tmp_path / "run" / "checkpoints" / "latest.pt")["format"]
    assert port_free(port) and port_free(mport)
