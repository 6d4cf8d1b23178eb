"""Bad input gets a clear error, fast: an unreachable endpoint, no actors, a port in use
(another run's learner: see test_learner_restart); and Ctrl-C at any moment leaves a
loadable checkpoint and no orphan."""

from __future__ import annotations

import os
import signal
import socket
import time

import pytest

from ddfg.records import read_jsonl
from learner import checkpoint as ckpt
from tests.service.helpers import (
    TINY,
    alive,
    ddfg,
    descendants,
    endpoint,
    free_port,
    port_free,
    wait_until,
)


def finish(p, timeout: float) -> tuple[int, float]:
    """Wait for ``p`` (killing it on timeout); (exit code, seconds since it started)."""
    try:
        return p.wait(timeout=timeout), time.monotonic() - p.t0
    finally:
        p.kill()


def no_traceback(p) -> None:
    assert "Traceback" not in p.stderr, p.output()


@pytest.mark.timeout(60)
def test_actor_at_an_unreachable_endpoint_retries_then_fails_clearly(tmp_path):
    ep = endpoint(free_port())  # nothing listens there
    p = ddfg(
        [
            "actor",
            *TINY,
            "run.id=nobody",
            "actor.id=0",
            f"transport.connect={ep}",
            "transport.connect_deadline_s=3",
        ],
        tmp_path,
        "actor",
    )
    code, took = finish(p, 45)
    err = p.stderr
    assert code != 0 and took >= 3, p.output()
    retries = [ln for ln in err.splitlines() if f"cannot reach {ep}, retrying in" in ln]
    assert len(retries) >= 2, p.output()  # it says so and backs off (0.5 s, 1 s, ...)
    assert f"ddfg: error: cannot reach {ep}" in err and "3s" in err, p.output()
    no_traceback(p)


@pytest.mark.timeout(60)
def test_zero_actors_is_a_config_error(tmp_path):
    run_dir = tmp_path / "run"
    p = ddfg(
        [
            "train",
            "run.mode=processes",
            *TINY,
            "run.num_actors=0",
            f"run.dir={run_dir}",
            f"transport.listen={endpoint(free_port())}",
            "metrics.port=0",
        ],
        tmp_path,
        "train",
    )
    code, _ = finish(p, 45)
    assert code == 2 and "run.num_actors" in p.stderr, p.output()
    assert not run_dir.exists()
    no_traceback(p)


@pytest.mark.timeout(90)
def test_a_port_in_use_is_named_and_fails_fast(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        free = free_port()
        cases = {
            "train": [
                "train",
                "run.mode=processes",
                *TINY,
                f"run.dir={tmp_path / 'a'}",
                f"transport.listen={endpoint(port)}",
                "metrics.port=0",
            ],
            "learner": [
                "learner",
                *TINY,
                f"run.dir={tmp_path / 'b'}",
                f"transport.listen={endpoint(port)}",
                "metrics.port=0",
            ],
            "metrics": [
                "train",
                "run.mode=processes",
                *TINY,
                f"run.dir={tmp_path / 'c'}",
                f"transport.listen={endpoint(free)}",
                f"metrics.port={port}",
            ],
            "router": ["router", "--listen", endpoint(port)],
        }
        procs = {name: ddfg(args, tmp_path, name) for name, args in cases.items()}
        for p in procs.values():
            code, took = finish(p, 45)
            assert code != 0 and str(port) in p.stderr, p.output()
            assert took < 30, p.output()
            assert "in use" in p.stderr, p.output()
            no_traceback(p)
        # a refused start leaves no run directory to trip over when retrying
        for d in "abc":
            assert not (tmp_path / d).exists(), d


def _ctrl_c(tmp_path, name: str, when) -> None:
    """``ddfg train`` (processes); SIGINT to its process group once ``when(run_dir)``."""
    port, mport = free_port(), free_port()
    run_dir = tmp_path / name
    p = ddfg(
        [
            "train",
            "run.mode=processes",
            *TINY,
            f"run.dir={run_dir}",
            f"run.id={name}",
            "run.total_env_steps=1000000",
            f"transport.listen={endpoint(port)}",
            f"metrics.port={mport}",
        ],
        tmp_path,
        name,
    )
    pids: set[int] = set()
    try:
        assert wait_until(lambda: when(p, run_dir) or p.poll() is not None, 60), p.output()
        pids = set(descendants(p.pid))
        assert p.poll() is None, p.output()
        os.killpg(p.pid, signal.SIGINT)  # Ctrl-C: the whole group (its own session)
        code, _ = finish(p, 60)
    finally:
        p.kill()
    assert code == 130, p.output()
    # a run stopped early says so, and how to go on (never reads as a finished one)
    assert "the run stopped at" in p.output() and "ddfg train --resume" in p.output()
    state = ckpt.load(run_dir / "checkpoints" / "latest.pt")
    assert state["format"] and state["learner"]["counters"]["env_steps"] >= 0
    assert wait_until(lambda: not any(alive(q) for q in pids), 10), [q for q in pids if alive(q)]
    assert port_free(port) and port_free(mport)
    no_traceback(p)
    return state


@pytest.mark.slow
@pytest.mark.timeout(90)
def test_ctrl_c_while_the_processes_start(tmp_path):
    # the learner and the actors exist but are still importing: signals wait for handlers
    _ctrl_c(tmp_path, "early", lambda p, d: len(descendants(p.pid)) >= 2)


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_ctrl_c_while_training(tmp_path):
    def training(p, run_dir):
        path = run_dir / "metrics.jsonl"
        return path.exists() and any(r.get("updates", 0) > 0 for r in read_jsonl(path))

    state = _ctrl_c(tmp_path, "mid", training)
    assert state["learner"]["counters"]["updates"] > 0
