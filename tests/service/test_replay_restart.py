"""``ddfg train run.mode=processes`` whose learner is SIGKILLed three times at random moments:
each restarted learner holds the Q replay it had at the kill (``replay.persist``, on by
default here), less at most the episodes still queued for its writer: the same count, the
same first and last episode ids, the ring in order."""

from __future__ import annotations

import random
import signal
import time

import pytest

from ddfg.records import read_jsonl
from learner.store import QUEUE_EPISODES
from tests.service.helpers import (
    TINY,
    ddfg,
    descendants,
    endpoint,
    free_port,
    kill_pid,
    port_free,
    scrape,
    wait_until,
)
from tests.service.test_supervision import by_title

pytestmark = [pytest.mark.slow]

CAPACITY = 24  # replay.q_episodes: segments of 2 episodes, the ring turns within seconds
LAST, FIRST = "ddfg_replay_last_id", "ddfg_replay_first_id"


def resumed_lines(run_dir) -> list[dict]:
    return [r for r in read_jsonl(run_dir / "metrics.jsonl") if r.get("resumed")]


def last_id(mport: int) -> float:
    return (scrape(mport, 1.0) or {}).get(LAST, -1)


@pytest.mark.timeout(200)
def test_a_learner_killed_three_times_comes_back_with_its_replay(tmp_path):
    seed = random.randrange(1 << 30)
    print(f"kill moments seeded {seed}")
    rng = random.Random(seed)
    port, mport, run = free_port(), free_port(), "replay-kill"
    run_dir = tmp_path / "run"
    p = ddfg(
        [
            "train",
            "run.mode=processes",
            *TINY,
            f"run.dir={run_dir}",
            f"run.id={run}",
            "run.total_env_steps=10000000",
            "run.num_actors=2",
            "run.learner_restarts=3",
            f"replay.q_episodes={CAPACITY}",
            "checkpoint.every_s=3",  # the replay on disk runs ahead of the checkpoint
            f"transport.listen={endpoint(port)}",
            f"metrics.port={mport}",
        ],
        tmp_path,
        "train",
    )
    last_seen = -1
    try:
        for k in range(3):
            # the learner (the first, or the one restarted) has taken new episodes
            target = max(CAPACITY + 5, last_seen + 8)
            assert wait_until(lambda t=target: last_id(mport) >= t, 90, 0.2), p.output()
            time.sleep(rng.uniform(0.0, 1.5))  # a random moment
            [pid] = by_title(p.pid, f"ddfg learner run={run}")
            before = scrape(mport, 1.0)
            kill_pid(pid, signal.SIGKILL)
            assert before is not None
            at_kill = int(before[LAST]), int(before[FIRST]), before["ddfg_replay_store_queue"]
            assert wait_until(lambda k=k: len(resumed_lines(run_dir)) == k + 1, 90), p.output()
            back = resumed_lines(run_dir)[k]
            first, last = back["replay_first_id"], back["replay_last_id"]
            n = back["replay_episodes"]
            print(
                f"kill {k + 1}: replay ids {at_kill[1]}..{at_kill[0]} at the kill "
                f"({at_kill[2]:.0f} queued at the scrape), {first}..{last} ({n}) back, "
                f"reloaded in {back['replay_reload_s']} s"
            )
            # nothing taken before the kill is lost but what the writer had queued (and
            # the one it was writing); the kill came a moment after the scrape
            assert at_kill[0] - QUEUE_EPISODES - 1 <= last <= at_kill[0] + 20, (at_kill, back)
            # the ring, in order: the newest CAPACITY ids, none missing
            assert n == CAPACITY and first == last - CAPACITY + 1, back
            # the ring on disk ends where the writer got to: its first id is earlier by
            # as many as it lost at its end (the ring in memory had dropped those for them)
            assert first >= at_kill[1] - (at_kill[0] - last), (at_kill, back)
            last_seen = last
        # the launcher used its three restarts; the run goes on with the third learner
        assert wait_until(lambda: last_id(mport) > last_seen, 60, 0.2), p.output()
        assert "restarting it from its checkpoint" in p.stderr and "(3/3)" in p.stderr
        assert "Traceback" not in p.stderr, p.output()
    finally:
        pids = descendants(p.pid)
        kill_pid(p.pid, signal.SIGTERM)
        try:
            rc = p.wait(timeout=60)
        finally:
            p.kill()
    assert rc == 130, p.output()
    assert wait_until(lambda: port_free(port) and port_free(mport), 10)
    assert all(not descendants(x) for x in pids)
