"""Helpers for the service tests: tiny configs, ddfg processes, /proc, Prometheus, stats.

Everything listens on 127.0.0.1 only; every process a test starts is ended by its pid.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from prometheus_client.parser import text_string_to_metric_families

from protocol import Stats, decode, keys
from protocol.transport import ZenohTransport
from tests.protocol.helpers import free_port, wait_until  # noqa: F401 (re-exported)

ROOT = Path(__file__).resolve().parents[2]

# a tiny HO-Predator-Prey: 20-step episodes, 2 envs per actor, quick evals
TINY = [
    "env.grid_size=5",
    "env.n_agents=3",
    "env.n_prey=2",
    "env.max_steps=20",
    "algo.n_factors=2",
    "run.envs_per_actor=2",
    "eval.episodes=2",
    "eval.every_env_steps=200",
    "run.progress=false",
]


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


@contextmanager
def terminal_sigint() -> Iterator[None]:
    """Processes started inside get SIGINT as a terminal's foreground job has it. When the
    tests run as a background job (``make test &``), SIGINT is ignored here, an ignored
    signal is inherited through exec, and a Ctrl-C test's launcher would never see one."""
    ignored = signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    if ignored:  # a Python handler is reset to SIG_DFL by exec: the child's Python installs its own
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        if ignored:
            signal.signal(signal.SIGINT, signal.SIG_IGN)


class Proc:
    """A ``python -m launch.cli ...`` process in its own session; output goes to files."""

    def __init__(self, args: list[str], log_dir: Path, name: str):
        log_dir.mkdir(parents=True, exist_ok=True)
        self.name, self.args = name, args
        self.out_path, self.err_path = log_dir / f"{name}.out", log_dir / f"{name}.err"
        self._out, self._err = open(self.out_path, "w"), open(self.err_path, "w")
        with terminal_sigint():
            self.p = subprocess.Popen(
                [sys.executable, "-m", "launch.cli", *args],
                cwd=ROOT,
                stdout=self._out,
                stderr=self._err,
                start_new_session=True,
            )
        self.pid = self.p.pid
        self.t0 = time.monotonic()

    def poll(self) -> int | None:
        return self.p.poll()

    def wait(self, timeout: float) -> int:
        return self.p.wait(timeout=timeout)

    @property
    def stdout(self) -> str:
        if not self._out.closed:
            self._out.flush()
        return self.out_path.read_text()

    @property
    def stderr(self) -> str:
        if not self._err.closed:
            self._err.flush()
        return self.err_path.read_text()

    def output(self) -> str:
        return f"--- {self.name} stdout\n{self.stdout}\n--- {self.name} stderr\n{self.stderr}"

    def kill(self) -> None:
        """SIGKILL this process and every descendant (by pid), then reap it."""
        for pid in [*descendants(self.pid), self.pid]:
            kill_pid(pid, signal.SIGKILL)
        try:
            self.p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        self._out.close()
        self._err.close()


def ddfg(args: list[str], log_dir: Path, name: str) -> Proc:
    return Proc(args, log_dir, name)


def kill_pid(pid: int, sig: int) -> None:
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        pass


def kill_child(pid: int) -> None:
    """SIGKILL ``pid`` if it is still a live child of this process (never a reused pid)."""
    st = _stat(pid)
    if st is not None and st[1] == os.getpid() and st[0] not in ("Z", "X"):
        kill_pid(pid, signal.SIGKILL)


class Supervisor:
    """``ProcessLauncher.supervise_once`` in a thread until ``close()``: restarts dead actors
    like ``wait()`` does, but stops before ``launcher.stop()`` (the launcher is not
    thread-safe: two threads reaping one child race)."""

    def __init__(self, launcher):
        self.launcher = launcher
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _run(self) -> None:
        while not self._stop.wait(0.1):
            self.launcher.supervise_once()

    def close(self) -> None:
        self._stop.set()
        self._th.join(timeout=10)


# ---------------------------------------------------------------- /proc


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, ppid) of a live process, None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            data = f.read()
    except (FileNotFoundError, ProcessLookupError):
        return None
    rest = data[data.rindex(")") + 2 :].split()
    return rest[0], int(rest[1])


def alive(pid: int) -> bool:
    """Running (a zombie is not)."""
    st = _stat(pid)
    return st is not None and st[0] not in ("Z", "X")


def children(pid: int) -> list[int]:
    out = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            st = _stat(int(name))
            if st is not None and st[1] == pid and st[0] not in ("Z", "X"):
                out.append(int(name))
    return sorted(out)


def descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        for c in children(todo.pop()):
            out.append(c)
            todo.append(c)
    return out


# ---------------------------------------------------------------- ports


def port_free(port: int) -> bool:
    """Nothing listens on 127.0.0.1:port (TIME_WAIT leftovers do not count)."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
            s.listen(1)
        except OSError:
            return False
    return True


# ---------------------------------------------------------------- Prometheus


def scrape(port: int, timeout_s: float = 2.0) -> dict[str, float] | None:
    """``{"name{label=value}": value}`` of the learner's /metrics; None if unreachable."""
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=timeout_s) as r:
            text = r.read().decode()
    except OSError:
        return None
    out = {}
    for fam in text_string_to_metric_families(text):
        for s in fam.samples:
            labels = ",".join(f"{k}={v}" for k, v in sorted(s.labels.items()))
            out[f"{s.name}{{{labels}}}" if labels else s.name] = s.value
    return out


def metric(m: dict[str, float] | None, name: str, default: float = 0.0) -> float:
    return default if m is None else m.get(name, default)


class Scraper:
    """Scrapes the learner every ``every_s`` in a thread; keeps every sample."""

    def __init__(self, port: int, every_s: float = 0.25):
        self.port, self.every_s = port, every_s
        self.samples: list[tuple[float, dict[str, float]]] = []
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            m = scrape(self.port, timeout_s=1.0)
            if m is not None:
                self.samples.append((time.monotonic(), m))

    @property
    def last(self) -> dict[str, float] | None:
        return self.samples[-1][1] if self.samples else None

    def value(self, name: str) -> float:
        return metric(self.last, name)

    def wait_for(self, pred: Callable[[dict[str, float]], bool], timeout_s: float) -> bool:
        return wait_until(lambda: self.last is not None and pred(self.last), timeout_s, 0.1)

    def close(self) -> None:
        self._stop.set()
        self._th.join(timeout=5)


# ---------------------------------------------------------------- actor stats over Zenoh


class StatsWatch:
    """A Zenoh client on the learner's endpoint collecting ``ddfg/{run}/stats/*``."""

    def __init__(self, port: int, run: str, user: str | None = None, password: str | None = None):
        self.run = run
        self.items: list[tuple[float, str, Stats]] = []
        self._lock = threading.Lock()
        self.t = ZenohTransport(
            "client",
            connect=[endpoint(port)],
            connect_deadline_s=60,
            retry_initial_s=0.2,
            retry_max_s=1.0,
            user=user,
            password=password,
        )
        self.t.subscribe(keys.stats_all(run), self._on)

    def _on(self, key: str, data: bytes) -> None:
        msg = decode(data, run=self.run, expect=Stats)
        with self._lock:
            self.items.append((time.monotonic(), keys.parse_actor(key), msg))

    def of(self, actor: str, since: float = 0.0) -> list[Stats]:
        with self._lock:
            return [m for t, a, m in self.items if a == actor and t >= since]

    def versions(self, actor: str) -> set[int]:
        return {int(m.weights_version) for m in self.of(actor)}

    def close(self) -> None:
        self.t.close()
