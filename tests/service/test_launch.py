"""ProcessLauncher's supervision with stand-in processes (fast, nothing is started), and the
port checks."""

from __future__ import annotations

import socket

import pytest

from ddfg import config as C
from launch import processes as launch
from launch.lifecycle import check_port_free, check_ports
from launch.processes import ProcessLauncher
from tests.service.helpers import endpoint, free_port


class FakeProcess:
    def __init__(self, exitcode=None):
        self.exitcode, self.pid = exitcode, 1

    def is_alive(self) -> bool:
        return self.exitcode is None

    def join(self, timeout=None) -> None:
        pass


@pytest.fixture
def launcher(monkeypatch):
    cfg = C.load_config(None, ["run.num_actors=1"])
    lc = ProcessLauncher(cfg, resume=False, backoff_s=1.0, max_backoff_s=8.0)
    started = []

    def start_actor(i):
        lc.incarnations[i] = lc.incarnations.get(i, -1) + 1
        lc.actors[i] = FakeProcess()
        lc.started[i] = clock[0]
        started.append(clock[0])

    clock = [100.0]
    monkeypatch.setattr(launch.time, "monotonic", lambda: clock[0])
    monkeypatch.setattr(lc, "_start_actor", start_actor)
    lc._start_actor(0)
    return lc, clock, started


def test_backoff_doubles_per_crash_and_waits_its_delay(launcher):
    lc, clock, started = launcher
    for n, delay in enumerate((1.0, 2.0, 4.0, 8.0, 8.0)):
        lc.actors[0].exitcode = -9  # crashed
        t_crash = clock[0]
        for _ in range(200):  # 20 s of ticks
            if len(started) == n + 2:
                break
            lc.supervise_once()
            clock[0] += 0.1
        assert len(started) == n + 2, f"crash {n} not restarted within 20 s"
        assert started[-1] - t_crash == pytest.approx(delay, abs=0.15), (n, started)
        clock[0] += 1.0
    assert lc.incarnations[0] == 5


def test_a_long_lived_actor_restarts_with_the_first_delay_again(launcher):
    lc, clock, started = launcher
    lc.restarts[0] = 3  # it crashed thrice long ago
    clock[0] += 1000.0
    lc.actors[0].exitcode = 1
    t_crash = clock[0]
    for _ in range(200):
        if lc.actors[0].is_alive():
            break
        lc.supervise_once()
        clock[0] += 0.1
    assert started[-1] - t_crash == pytest.approx(1.0, abs=0.15)


def test_a_clean_exit_is_not_restarted(launcher):
    lc, clock, started = launcher
    lc.actors[0].exitcode = 0
    for _ in range(100):
        lc.supervise_once()
        clock[0] += 1.0
    assert len(started) == 1


def test_port_checks_name_the_port_and_ignore_time_wait():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        with pytest.raises(C.ConfigError, match=f"transport.listen.*{port}.*in use"):
            check_port_free(endpoint(port))
        cfg = C.load_config(
            None, [f"transport.listen={endpoint(free_port())}", f"metrics.port={port}"]
        )
        with pytest.raises(C.ConfigError, match=f"metrics.port {port}"):
            check_ports(cfg)
    # a port whose last connection is in TIME_WAIT (a run that just ended) is free
    srv = socket.socket()
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    cli = socket.create_connection(("127.0.0.1", port))
    conn, _ = srv.accept()
    conn.close()  # the server side closes first: its end waits in TIME_WAIT
    cli.close()
    srv.close()
    check_port_free(endpoint(port))
