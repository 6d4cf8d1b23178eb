"""``ddfg train run.mode=processes`` through the real CLI: a learner and two actors over
Zenoh on loopback, a short budget; and the same metrics.jsonl keys as local mode."""

from __future__ import annotations

import pytest

from ddfg.records import read_jsonl
from learner import checkpoint as ckpt
from protocol.transport import TransportError, ZenohTransport
from tests.service.helpers import (
    TINY,
    Scraper,
    StatsWatch,
    alive,
    ddfg,
    descendants,
    endpoint,
    free_port,
    port_free,
    wait_until,
)

pytestmark = [pytest.mark.slow]


def eval_keys(run_dir) -> list[set[str]]:
    return [set(r) for r in read_jsonl(run_dir / "metrics.jsonl") if "test_return_mean" in r]


@pytest.mark.timeout(150)
def test_two_actors_train_the_learner_and_everything_exits(tmp_path):
    port, mport = free_port(), free_port()
    run_dir, run = tmp_path / "proc", "svc-proc"
    users = tmp_path / "users.txt"  # Zenoh user/password auth between the processes
    users.write_text("ddfg:s3cret\n")
    p = ddfg(
        [
            "train",
            "run.mode=processes",
            *TINY,
            f"run.dir={run_dir}",
            f"run.id={run}",
            "run.total_env_steps=1200",
            # the learner is the bottleneck (as in a real run), so episodes queue up
            "replay.update_every_episodes=1",
            "replay.updates_per_round=12",
            "run.num_actors=2",
            f"transport.listen={endpoint(port)}",
            f"metrics.port={mport}",
            f"transport.dictionary_file={users}",
            "transport.user=ddfg",
            "transport.password=s3cret",
        ],
        tmp_path,
        "train",
    )
    scraper = watch = None
    pids: list[int] = []
    try:
        scraper = Scraper(mport)
        watch = StatsWatch(port, run, user="ddfg", password="s3cret")
        # a client with the wrong password is refused
        with pytest.raises(TransportError, match=str(port)):
            ZenohTransport(
                "client",
                connect=[endpoint(port)],
                user="ddfg",
                password="guess",
                connect_deadline_s=0.5,
                retry_initial_s=0.2,
            ).open().close()
        # the launcher's children: the learner and both actors (plus mp's resource tracker)
        wait_until(lambda: len(descendants(p.pid)) >= 3 or p.poll() is not None, 30)
        pids = descendants(p.pid)
        assert p.wait(timeout=120) == 0, p.output()
    finally:
        if watch is not None:
            watch.close()
        if scraper is not None:
            scraper.close()
        p.kill()

    # the learner trained on episodes from both actors
    m = scraper.last
    assert m is not None, "the learner's /metrics never answered"
    per_actor = {a: m.get(f"ddfg_actor_episodes_total{{actor={a}}}", 0) for a in ("0", "1")}
    assert all(v > 0 for v in per_actor.values()), (per_actor, p.output())
    assert sum(per_actor.values()) == m["ddfg_episodes_received_total"]
    assert m["ddfg_learner_updates_total"] > 0
    lines = read_jsonl(run_dir / "metrics.jsonl")
    assert lines[-1]["env_steps"] >= 1200 and lines[-1]["updates"] > 0
    # evaluations as configured (every 200 env steps), never starved by training: a learner
    # pass that drained the queue once evaluated only every ~40k steps of a 2M run
    evals = [r["env_steps"] for r in lines if "test_return_mean" in r and not r.get("final")]
    gaps = [b - a for a, b in zip(evals, evals[1:])]
    assert len(evals) >= 4 and max(gaps) <= 600, evals
    assert lines[-1]["episodes"] >= m["ddfg_episodes_received_total"]
    # each actor applied at least one published update: its episodes went through >= 2
    # weight versions (counted by the learner; a late subscriber can miss early stats)
    for a in ("0", "1"):
        assert m[f"ddfg_actor_weights_versions{{actor={a}}}"] >= 2, (a, m)
        assert m[f"ddfg_actor_weights_version{{actor={a}}}"] <= m["ddfg_weights_version"]
        # and its stats reached the run's stats key, carrying a version it applied
        assert watch.versions(a), (a, "no stats")
        assert max(watch.versions(a)) <= m["ddfg_weights_version"]
    # outputs of the run
    for name in ("config.yaml", "metrics.jsonl", "learning_curve.png"):
        assert (run_dir / name).exists(), name
    assert ckpt.load(run_dir / "checkpoints" / "latest.pt")["format"]
    # every process exited and no port stays bound
    assert len(pids) >= 3, pids
    assert wait_until(lambda: not any(alive(q) for q in pids), 10), [q for q in pids if alive(q)]
    assert port_free(port) and port_free(mport)

    # local mode writes the same metrics.jsonl keys on its evaluation lines
    local_dir = tmp_path / "local"
    q = ddfg(
        [
            "train",
            "run.mode=local",
            *TINY,
            f"run.dir={local_dir}",
            "run.id=svc-local",
            "run.total_env_steps=200",
            "metrics.port=0",
        ],
        tmp_path,
        "local",
    )
    try:
        assert q.wait(timeout=90) == 0, q.output()
    finally:
        q.kill()
    proc_keys, local_keys = eval_keys(run_dir), eval_keys(local_dir)
    assert proc_keys and local_keys
    assert proc_keys[0] == local_keys[0]  # the evaluation before any training
    assert set.union(*proc_keys) == set.union(*local_keys)
    assert proc_keys[-1] == local_keys[-1]


@pytest.mark.timeout(300)
def test_processes_mode_evaluates_every_every_env_steps(tmp_path):
    """A processes-mode run of 8k env steps evaluates as configured: consecutive evaluation
    lines of metrics.jsonl lie at most ``every + R * L`` env steps apart (E =
    eval.every_env_steps, L = the episode limit, R = num_actors * envs_per_actor).

    The bound: an evaluation line carries the learner's env steps when it was due, s_i;
    the next one is due at ``(s_i // E + 1) * E <= s_i + E``. The learner's pass looks at
    evaluation first and then takes one queued episode (at most L steps), so once the
    previous (background) evaluation has finished, the next starts before the pass that
    would take its count past ``due + L - 1``: a gap of at most E + L - 1. The rest of the
    margin, one round of episodes (one from each of the R actor envs, R * L steps in all),
    lets that evaluation still run meanwhile: it steps one batch env for at most L steps
    (eval.episodes = 2), while the actors must each step theirs L times to deliver those
    episodes. A learner that drains the queue in one pass (the regression this guards
    against) starved the evaluation thread: a 2M run was evaluated every ~40k steps."""
    port, mport = free_port(), free_port()
    run_dir = tmp_path / "cadence"
    every, limit, actors, envs = 1000, 20, 2, 2  # limit, envs: TINY's
    p = ddfg(
        [
            "train",
            "run.mode=processes",
            *TINY,
            f"run.dir={run_dir}",
            "run.id=svc-cadence",
            "run.total_env_steps=8000",
            f"eval.every_env_steps={every}",
            "eval.episodes=2",
            f"run.num_actors={actors}",
            f"transport.listen={endpoint(port)}",
            f"metrics.port={mport}",
        ],
        tmp_path,
        "train",
    )
    try:
        assert p.wait(timeout=270) == 0, p.output()
    finally:
        p.kill()
    assert f"env.max_steps={limit}" in TINY and f"run.envs_per_actor={envs}" in TINY
    lines = read_jsonl(run_dir / "metrics.jsonl")
    assert lines[-1]["env_steps"] >= 8000
    evals = [r["env_steps"] for r in lines if "test_return_mean" in r and not r.get("final")]
    gaps = [b - a for a, b in zip(evals, evals[1:])]
    bound = every + actors * envs * limit
    assert evals and evals[0] == 0, evals  # the evaluation before any training
    assert len(evals) >= 8000 // bound and max(gaps) <= bound, (bound, evals)
