"""Helpers for the Ray tests: a private Ray environment (its own temp dir, auth token,
loopback-only addresses, and a marker in every process it starts, so the tests find and end
exactly those processes by pid), a Zenoh observer of a run, polling."""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MARK = "DDFG_RAY_TEST_MARK"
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
    "run.num_actors=2",
    "checkpoint.every_s=5",
]
_RAY_CLI = "import sys; from ray.scripts.scripts import main; sys.exit(main())"


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (ephemeral range: never in Ray's
    worker port range 10002-19999)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening(port: int) -> bool:
    """Whether any socket on this machine LISTENs on TCP ``port`` (any address)."""
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            with open(name) as f:
                rows = f.read().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            local, state = row.split()[1], row.split()[3]
            if state == "0A" and int(local.rsplit(":", 1)[1], 16) == port:
                return True
    return False


def port_listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def wait_until(pred: Callable[[], bool], timeout_s: float, every_s: float = 0.2) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(every_s)
    return pred()


def scrape(port: int, name: str) -> float | None:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=2) as r:
            text = r.read().decode()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith(name + " "):
            return float(line.split()[1])
    return None


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


class RayEnv:
    """Environment for a private Ray: a short temp dir (Unix socket paths stay short),
    a fresh auth token, loopback node addresses, and ``MARK`` in every process's env."""

    def __init__(self) -> None:
        self.dir = tempfile.mkdtemp(prefix="ddfgray", dir="/tmp")
        self.mark = secrets.token_hex(8)
        env = {
            k: v
            for k, v in os.environ.items()
            if k not in ("RAY_ADDRESS", "RAY_AUTH_MODE", "RAY_AUTH_TOKEN_PATH")
        }
        env.update(
            {
                "RAY_TMPDIR": self.dir,  # ray.init's temp dir and its "running cluster" lookup
                "RAY_AUTH_TOKEN": secrets.token_hex(16),
                # Ray's non-cluster mode: node IP 127.0.0.1, so all its traffic stays on loopback
                "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
                "RAY_USAGE_STATS_ENABLED": "0",
                "RAY_worker_niceness": "0",
                "PYTHONUNBUFFERED": "1",
                MARK: self.mark,
            }
        )
        self.env = env

    def pids(self) -> list[int]:
        """Every live process of this environment: started with its marker, or working in,
        naming or holding a file in its temp dir, or a descendant of one of those (Ray's
        agents retitle themselves over their environment block, and outlive a raylet)."""
        needle = f"{MARK}={self.mark}".encode()
        parent: dict[int, int] = {}
        ours: set[int] = set()
        for p in os.listdir("/proc"):
            if not p.isdigit() or int(p) == os.getpid():
                continue
            pid = int(p)
            try:
                with open(f"/proc/{p}/stat") as f:
                    parent[pid] = int(f.read().rsplit(")", 1)[1].split()[1])
                with open(f"/proc/{p}/cmdline", "rb") as f:
                    cmdline = f.read()
                with open(f"/proc/{p}/environ", "rb") as f:
                    environ = f.read().split(b"\0")
                cwd = os.readlink(f"/proc/{p}/cwd")
            except OSError:
                continue
            if (
                needle in environ
                or self.dir.encode() in cmdline
                or cwd == self.dir
                or cwd.startswith(self.dir + "/")
                or self._holds_file_in_dir(p)
            ):
                ours.add(pid)
        grew = True
        while grew:
            kids = {c for c, pp in parent.items() if pp in ours and c not in ours}
            ours |= kids
            grew = bool(kids)
        return sorted(ours)

    def _holds_file_in_dir(self, pid: str) -> bool:
        """An open file under the temp dir (Ray's session logs, sockets)."""
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            return False
        for fd in fds:
            try:
                if os.readlink(f"/proc/{pid}/fd/{fd}").startswith(self.dir + "/"):
                    return True
            except OSError:
                continue
        return False

    def actor_pids(self) -> list[int]:
        out = []
        for p in self.pids():
            try:
                with open(f"/proc/{p}/cmdline", "rb") as f:
                    if f.read().startswith(b"ray::DDFGActor"):
                        out.append(p)
            except OSError:
                continue
        return out

    def kill_all(self, grace_s: float = 5.0) -> list[int]:
        """SIGTERM every process of this environment, SIGKILL what is left after
        ``grace_s``; returns the pids it found."""
        found = self.pids()  # before any dies: its children are still known as such
        for p in found:
            try:
                os.kill(p, signal.SIGTERM)
            except ProcessLookupError:
                pass

        def left() -> set[int]:
            return {p for p in found if _running(p)} | set(self.pids())

        wait_until(lambda: not left(), grace_s)
        for p in left():
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
        wait_until(lambda: not left(), 5.0)
        return found

    def close(self) -> None:
        self.kill_all()
        shutil.rmtree(self.dir, ignore_errors=True)


class RayHead:
    """``ray start --head`` in a ``RayEnv``, on loopback and free ports."""

    def __init__(self, renv: RayEnv, num_cpus: int = 2) -> None:
        self.renv = renv
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        cmd = [
            sys.executable,
            "-c",
            _RAY_CLI,
            "start",
            "--head",
            "--num-cpus",
            str(num_cpus),
            "--temp-dir",
            os.path.join(renv.dir, "ray"),
            "--port",
            str(self.port),
            "--node-ip-address",
            "127.0.0.1",
            "--include-dashboard=false",
            "--disable-usage-stats",
            "--object-store-memory",
            str(200 * 1024 * 1024),
            "--dashboard-agent-listen-port",
            str(free_port()),
        ]
        p = subprocess.run(
            cmd, env=renv.env, capture_output=True, text=True, timeout=120, cwd=renv.dir
        )
        if p.returncode != 0:
            raise RuntimeError(f"ray start failed ({p.returncode}):\n{p.stdout}\n{p.stderr}")

    def alive(self) -> bool:
        return port_listening(self.port)


def start_train(renv: RayEnv, args: list[str], log: Path) -> subprocess.Popen:
    """``python -m launch.cli train ...`` in its own session (a Ctrl-C goes to its group)."""
    from tests.service.helpers import terminal_sigint

    f = open(log, "w")
    with terminal_sigint():
        return subprocess.Popen(
            [sys.executable, "-m", "launch.cli", "train", *args],
            env=renv.env,
            cwd=ROOT,
            stdout=f,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )


def stop_proc(p: subprocess.Popen) -> None:
    if p.poll() is None:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        p.wait(timeout=10)


class Observer:
    """A Zenoh client of the learner: episodes and stats per actor, liveliness changes."""

    def __init__(
        self, run: str, port: int, proc: subprocess.Popen, log: Path, timeout_s: float = 120
    ):
        from protocol import Stats, decode, keys
        from protocol.transport import ZenohTransport

        self.run = run
        self.stats: dict[str, int] = {}
        self.episodes: dict[str, int] = {}
        self.alive: list[tuple[float, str, bool]] = []
        self._lock = threading.Lock()
        # open only once the learner listens (an open retrying against nothing holds a lock)
        if not wait_until(lambda: port_listening(port) or proc.poll() is not None, timeout_s):
            raise AssertionError(
                f"the learner did not listen on {port} in {timeout_s}s:\n{log.read_text()[-3000:]}"
            )
        if proc.poll() is not None:
            raise AssertionError(
                f"ddfg train exited early ({proc.returncode}):\n{log.read_text()[-3000:]}"
            )

        def on_stats(key: str, data: bytes) -> None:
            try:
                msg = decode(data, run=run, expect=Stats)
            except Exception:
                return
            with self._lock:
                self.stats[msg.sender] = self.stats.get(msg.sender, 0) + 1

        def on_episode(key: str, data: bytes) -> None:
            actor = "actor/" + keys.parse_actor(key)
            with self._lock:
                self.episodes[actor] = self.episodes.get(actor, 0) + 1

        def on_alive(key: str, alive: bool) -> None:
            with self._lock:
                self.alive.append(
                    (time.monotonic(), key.rsplit("/", 2)[-2] + "/" + key.rsplit("/", 1)[-1], alive)
                )

        self.t = ZenohTransport(
            mode="client",
            connect=f"tcp/127.0.0.1:{port}",
            connect_deadline_s=20,
            retry_initial_s=0.2,
            retry_max_s=0.5,
        )
        self.t.open()
        self.t.subscribe(keys.stats_all(run), on_stats)
        self.t.subscribe(keys.episodes_all(run), on_episode)
        self.t.watch_liveliness(keys.alive_all(run), on_alive)

    def senders(self) -> set[str]:
        """Actors whose stats we saw."""
        with self._lock:
            return set(self.stats)

    def episode_counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self.episodes)

    def events(self) -> list[tuple[float, str, bool]]:
        with self._lock:
            return list(self.alive)

    def close(self) -> None:
        self.t.close()
