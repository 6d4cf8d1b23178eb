"""SIGKILL the learner (``ddfg learner`` + two ``ddfg actor`` processes): latest.pt still
loads, ``ddfg learner --resume`` on the same run.dir and port continues from it with the
same counters, and the same actor processes reconnect and stream again. On the way, an
actor started with another run.id fails with an error naming both run ids."""

from __future__ import annotations

import signal

import pytest

from ddfg.records import read_jsonl
from learner import checkpoint as ckpt
from tests.service.helpers import (
    TINY,
    Scraper,
    ddfg,
    endpoint,
    free_port,
    kill_pid,
    port_free,
    wait_until,
)

pytestmark = [pytest.mark.slow]

EPISODES = "ddfg_episodes_received_total"


def counters(path) -> dict:
    return ckpt.load(path)["learner"]["counters"]


@pytest.mark.timeout(180)
def test_learner_killed_resumes_from_its_checkpoint_and_actors_reconnect(tmp_path):
    port, mport, run = free_port(), free_port(), "svc-resume"
    run_dir = tmp_path / "run"
    latest = run_dir / "checkpoints" / "latest.pt"
    common = [*TINY, f"transport.listen={endpoint(port)}"]
    learner_args = [
        *common,
        f"run.dir={run_dir}",
        f"metrics.port={mport}",
        "checkpoint.every_s=2",
        "run.total_env_steps=1000000",
    ]
    procs = []
    scraper = None
    try:
        learner = ddfg(["learner", *learner_args, f"run.id={run}"], tmp_path, "learner1")
        procs.append(learner)
        actors = [
            ddfg(
                [
                    "actor",
                    *common,
                    f"run.id={run}",
                    f"actor.id={i}",
                    f"transport.connect={endpoint(port)}",
                ],
                tmp_path,
                f"actor{i}",
            )
            for i in range(2)
        ]
        procs += actors
        # an actor given another run.id says which run the learner there serves
        typo = ddfg(
            [
                "actor",
                *common,
                "run.id=a-typo",
                "actor.id=9",
                f"transport.connect={endpoint(port)}",
                "transport.connect_deadline_s=120",
            ],
            tmp_path,
            "typo",
        )
        procs.append(typo)
        scraper = Scraper(mport, every_s=0.2)
        # training, and a periodic checkpoint taken after some updates
        assert scraper.wait_for(lambda m: m.get("ddfg_learner_updates_total", 0) >= 8, 90), (
            learner.output()
        )
        assert wait_until(lambda: latest.exists() and counters(latest)["updates"] > 0, 20)

        assert typo.wait(timeout=40) != 0, typo.output()
        assert "'a-typo'" in typo.stderr and f"'{run}'" in typo.stderr, typo.output()
        assert "Traceback" not in typo.stderr, typo.output()
        assert learner.poll() is None and all(a.poll() is None for a in actors)

        kill_pid(learner.pid, signal.SIGKILL)
        learner.wait(timeout=10)
        saved = counters(latest)  # the file a SIGKILL interrupted at any point still loads
        assert saved["updates"] > 0
        lines_before = len(read_jsonl(run_dir / "metrics.jsonl"))
        scraper.close()
        assert all(a.poll() is None for a in actors), [a.output() for a in actors]

        learner2 = ddfg(["learner", "--resume", *learner_args], tmp_path, "learner2")
        procs.append(learner2)
        scraper = Scraper(mport, every_s=0.2)
        # the resumed learner's first line: exactly the checkpoint's counters
        assert wait_until(lambda: len(read_jsonl(run_dir / "metrics.jsonl")) > lines_before, 60), (
            learner2.output()
        )
        first = read_jsonl(run_dir / "metrics.jsonl")[lines_before]
        assert first.get("resumed") is True, first
        for k in ("env_steps", "updates", "version", "episodes"):
            assert first[k] == saved[k], (k, first, saved)
        # the same actor processes reconnect and stream again; the learner trains on them
        assert scraper.wait_for(
            lambda m: (
                all(m.get(f"ddfg_actor_episodes_total{{actor={i}}}", 0) > 0 for i in range(2))
                and m.get("ddfg_learner_updates_total", 0) > 0
            ),
            60,
        ), learner2.output()
        assert all(a.poll() is None for a in actors)
        resumed = read_jsonl(run_dir / "metrics.jsonl")[lines_before:]
        assert all(r["updates"] >= saved["updates"] for r in resumed)
        assert scraper.wait_for(lambda m: m["ddfg_weights_version"] > saved["version"], 30)

        # SIGTERM before the budget: the learner exits cleanly, the actors only pause (a
        # restarted learner resumes the run); SIGTERM ends them, exit 0
        kill_pid(learner2.pid, signal.SIGTERM)
        assert learner2.wait(timeout=30) == 0, learner2.output()
        assert not wait_until(lambda: any(a.poll() is not None for a in actors), 3), [
            a.output() for a in actors
        ]
        for a in actors:
            kill_pid(a.pid, signal.SIGTERM)
        for a in actors:
            assert a.wait(timeout=20) == 0, a.output()
        assert counters(latest)["env_steps"] >= saved["env_steps"]
    finally:
        if scraper is not None:
            scraper.close()
        for p in procs:
            p.kill()
    assert port_free(port) and port_free(mport)
