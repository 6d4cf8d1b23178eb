"""``ddfg train run.mode=processes`` under the ways its processes die, through the real CLI:
SIGKILL the launcher (nothing of the run outlives it), SIGKILL the learner (restarted from
its checkpoint, the actors pause and go on), SIGKILL an actor (back within seconds), a
learner that fails at start (shown once, not restarted); the process titles name role,
id and run."""

from __future__ import annotations

import signal
import time

import pytest

from ddfg.records import read_jsonl
from learner import checkpoint as ckpt
from tests.service.helpers import (
    TINY,
    Scraper,
    StatsWatch,
    alive,
    ddfg,
    descendants,
    endpoint,
    free_port,
    kill_pid,
    port_free,
    wait_until,
)

pytestmark = [pytest.mark.slow]

UPDATES, EPISODES = "ddfg_learner_updates_total", "ddfg_episodes_received_total"


def title(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return ""


def by_title(root: int, prefix: str) -> list[int]:
    """Live descendants of ``root`` whose title starts with ``prefix``."""
    return [p for p in descendants(root) if title(p).startswith(prefix)]


def start(tmp_path, run: str, *extra: str):
    port, mport = free_port(), free_port()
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
            "checkpoint.every_s=2",
            f"transport.listen={endpoint(port)}",
            f"metrics.port={mport}",
            *extra,
        ],
        tmp_path,
        "train",
    )
    return p, port, mport, run_dir


@pytest.mark.timeout(120)
def test_sigkill_of_the_launcher_leaves_no_process_of_the_run(tmp_path):
    run = "sup-orphan"
    p, port, mport, run_dir = start(tmp_path, run, "run.progress=true")
    scraper = None
    try:
        scraper = Scraper(mport)
        assert scraper.wait_for(lambda m: m.get(UPDATES, 0) >= 4, 90), p.output()
        # the titles name the role, the actor id and the run
        learner = by_title(p.pid, f"ddfg learner run={run}")
        assert len(learner) == 1, [title(x) for x in descendants(p.pid)]
        for i in range(2):
            assert len(by_title(p.pid, f"ddfg actor {i} run={run}")) == 1
        assert title(p.pid).startswith(f"ddfg train run={run}")
        pids = descendants(p.pid)  # learner, actors, multiprocessing's resource tracker
        assert len(pids) >= 3
        scraper.close()
        t0 = time.monotonic()
        kill_pid(p.pid, signal.SIGKILL)  # no finally, no atexit: only the children's guards
        p.wait(timeout=10)
        assert wait_until(lambda: not any(alive(x) for x in pids), 10), [
            (x, title(x)) for x in pids if alive(x)
        ]
        print(f"every process of the run gone {time.monotonic() - t0:.1f}s after SIGKILL")
        assert wait_until(lambda: port_free(port) and port_free(mport), 5)
    finally:
        if scraper is not None:
            scraper.close()
        p.kill()
    # the orphaned learner said why it stopped, and checkpointed first
    assert "the launcher (pid" in p.stderr and "is gone" in p.stderr, p.output()
    # stderr was a file: plain progress lines, no terminal control
    err = p.stderr
    assert "\r" not in err and "\x1b[" not in err, err
    lines = [x for x in err.splitlines() if " env steps (" in x]
    assert lines and all("/10,000,000 env steps" in x and "ETA" in x for x in lines), err
    lines = read_jsonl(run_dir / "metrics.jsonl")
    assert lines[-1].get("final") is True, lines[-1]
    assert (
        ckpt.load(run_dir / "checkpoints" / "latest.pt")["learner"]["counters"]["updates"]
        == lines[-1]["updates"]
        > 0
    )


@pytest.mark.timeout(180)
def test_a_killed_learner_is_restarted_from_its_checkpoint_and_a_killed_actor_comes_back(tmp_path):
    run = "sup-restart"
    p, port, mport, run_dir = start(tmp_path, run)
    latest = run_dir / "checkpoints" / "latest.pt"
    scraper = watch = None
    try:
        scraper = Scraper(mport, every_s=0.2)
        assert scraper.wait_for(lambda m: m.get(UPDATES, 0) >= 8, 90), p.output()
        assert wait_until(lambda: ckpt.load(latest)["learner"]["counters"]["updates"] > 0, 20)
        actors = {i: by_title(p.pid, f"ddfg actor {i} run={run}") for i in range(2)}
        [old] = by_title(p.pid, f"ddfg learner run={run}")
        n_lines = len(read_jsonl(run_dir / "metrics.jsonl"))
        kill_pid(old, signal.SIGKILL)
        saved = ckpt.load(latest)["learner"]["counters"]
        scraper.close()
        # a new learner process (after the 1 s backoff) that resumed with those counters
        assert wait_until(
            lambda: (
                len(by_title(p.pid, f"ddfg learner run={run}")) == 1
                and old not in by_title(p.pid, "ddfg learner")
            ),
            20,
        ), p.output()
        assert wait_until(
            lambda: any(r.get("resumed") for r in read_jsonl(run_dir / "metrics.jsonl")[n_lines:]),
            60,
        )
        first = next(r for r in read_jsonl(run_dir / "metrics.jsonl")[n_lines:] if r.get("resumed"))
        for k in ("env_steps", "updates", "version", "episodes"):
            assert first[k] == saved[k], (k, first, saved)
        assert "restarting it from its checkpoint" in p.stderr, p.output()
        # the actors paused and went on: the same processes, and training continues
        assert {i: by_title(p.pid, f"ddfg actor {i} run={run}") for i in range(2)} == actors
        scraper = Scraper(mport, every_s=0.2)
        assert scraper.wait_for(
            lambda m: (
                m.get(UPDATES, 0) > 0 and m.get(EPISODES, 0) > 0 and m.get("ddfg_actors_alive") == 2
            ),
            60,
        ), p.output()
        u0, e0 = scraper.value(UPDATES), scraper.value(EPISODES)
        assert scraper.wait_for(lambda m: m.get(UPDATES, 0) > u0 and m.get(EPISODES, 0) > e0, 30)
        assert p.poll() is None

        # SIGKILL an actor: a new one (same id) is back within 10 s, on the current weights
        watch = StatsWatch(port, run)
        [victim] = actors[1]
        version = scraper.value("ddfg_weights_version")
        t_kill = time.monotonic()
        kill_pid(victim, signal.SIGKILL)
        assert wait_until(
            lambda: [x for x in by_title(p.pid, f"ddfg actor 1 run={run}") if x != victim], 10
        ), p.output()
        # (its first stats come once it has imported torch and pulled the weights: seconds
        # on a quiet machine, more beside other runs)
        assert wait_until(lambda: len(watch.of("1", since=t_kill)) >= 1, 40)
        print(f"actor 1 back on weights after {time.monotonic() - t_kill:.1f}s")
        assert watch.of("1", since=t_kill)[0].weights_version >= version
        assert scraper.wait_for(lambda m: m.get("ddfg_actors_alive") == 2, 20)
    finally:
        if watch is not None:
            watch.close()
        if scraper is not None:
            scraper.close()
        pids = descendants(p.pid)
        kill_pid(p.pid, signal.SIGTERM)
        try:
            rc = p.wait(timeout=60)
        finally:
            p.kill()
    assert rc == 130, p.output()
    # the spawn context's resource tracker ends on its own once the launcher's pipe closes:
    # moments after the launcher, later on a loaded machine (as the SIGKILL test allows)
    assert wait_until(lambda: not any(alive(x) for x in pids), 10), [
        (x, title(x)) for x in pids if alive(x)
    ]
    assert port_free(port) and port_free(mport)


@pytest.mark.timeout(120)
def test_a_learner_that_fails_at_start_is_not_restarted_and_the_error_shows_once(tmp_path):
    from ddfg import config as C
    from launch.local import prepare_run

    port, mport = free_port(), free_port()
    run_dir = tmp_path / "run"
    common = [
        "run.mode=processes",
        *TINY,
        f"run.dir={run_dir}",
        "run.num_actors=1",
        f"transport.listen={endpoint(port)}",
        f"metrics.port={mport}",
    ]
    prepare_run(C.load_config(None, [*common, "run.total_env_steps=100"]), resume=False)
    (run_dir / "checkpoints").mkdir()
    (run_dir / "checkpoints" / "latest.pt").write_bytes(b"not a checkpoint")
    p = ddfg(["train", "--resume", *common, "run.total_env_steps=400"], tmp_path, "resume")
    try:
        rc = p.wait(timeout=60)
    finally:
        p.kill()
    assert rc != 0, p.output()
    assert p.stderr.count("is corrupt or not a DDFG checkpoint") == 1, p.output()
    assert "restarting" not in p.stderr, p.output()
    assert port_free(port) and port_free(mport)


def _read_all(fd: int, proc, timeout_s: float) -> str:
    import os
    import select

    out, deadline = b"", time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        r, _, _ = select.select([fd], [], [], 0.5)
        if r:
            try:
                chunk = os.read(fd, 65536)
            except OSError:  # EIO: the other side closed
                break
            if not chunk:
                break
            out += chunk
        elif proc.poll() is not None:
            break
    return out.decode(errors="replace")


@pytest.mark.timeout(150)
def test_processes_mode_shows_a_live_progress_line_on_a_terminal_and_a_summary(tmp_path):
    import os
    import pty
    import subprocess
    import sys

    from tests.service.helpers import ROOT

    port, mport = free_port(), free_port()
    run_dir = tmp_path / "run"
    args = [
        "train",
        "run.mode=processes",
        *TINY,
        "run.progress=true",
        f"run.dir={run_dir}",
        "run.id=sup-progress",
        "run.total_env_steps=1500",
        "run.num_actors=2",
        f"transport.listen={endpoint(port)}",
        f"metrics.port={mport}",
    ]
    import fcntl
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 160, 0, 0))  # 160 columns
    p = subprocess.Popen(
        [sys.executable, "-m", "launch.cli", *args],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=slave,
        start_new_session=True,
    )
    os.close(slave)
    try:
        text = _read_all(master, p, 120)
        rc = p.wait(timeout=30)
    finally:
        os.close(master)
        if p.poll() is None:
            p.kill()
            p.wait()
    assert rc == 0, text
    # a tqdm bar (redrawn with carriage returns) with the learner's stats in its postfix
    assert "\r" in text and "1500/1500" in text.replace(",", ""), text
    bar = [x for x in text.split("\r") if "actors 2/2" in x]
    assert bar and any("lag " in x and "test " in x and "step/s" in x for x in bar), text
    # the summary names the run, its budget, the test returns and where the outputs are
    assert f"run {run_dir}: 1,500 env steps in" in text, text
    assert "test return: final" in text and "best" in text
    assert f"curve {run_dir / 'learning_curve.png'}" in text
    assert f"checkpoint {run_dir / 'checkpoints' / 'latest.pt'}" in text
    assert "(not written)" not in text
