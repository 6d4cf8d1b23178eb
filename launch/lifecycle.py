"""Process lifecycle for the service's children: titles that name them, and dying with the
launcher however it died.

A child of ``ddfg train`` (learner, actor) must not outlive the launcher: a SIGKILLed or
OOM-killed launcher runs no ``finally``, so nothing would tell its children. Two guards:

- Linux's parent-death signal (``prctl(PR_SET_PDEATHSIG, SIGTERM)``): the kernel sends
  SIGTERM the moment the parent goes. It fires when the *thread* that forked the child
  ends, so the launcher asks for it only for children it starts from its main thread.
- A portable watch: a daemon thread that polls ``os.getppid()``; once the parent is gone
  (the child was re-parented) it logs why and sends itself SIGTERM.

Either way the child's own SIGTERM path runs (the learner checkpoints, actors stop); if that
has not ended the process within ``ORPHAN_GRACE_S`` the watch exits it hard.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import socket
import sys
import threading
import time

from ddfg import config as C
from learner.metrics import metrics_addr

log = logging.getLogger("launch.lifecycle")

PR_SET_PDEATHSIG = 1
WATCH_EVERY_S = 0.5
ORPHAN_GRACE_S = 60.0  # the learner's final checkpoint gets this long before a hard exit


def set_title(role: str, run: str | None, ident: str | int | None = None) -> str:
    """Set the process title ``ddfg ROLE [ID] run=RUN`` (what ``ps`` and ``top`` show);
    returns it. Without setproctitle only the thread name changes."""
    parts = ["ddfg", role, *([str(ident)] if ident is not None else []), f"run={run}"]
    title = " ".join(parts)
    try:
        import setproctitle

        setproctitle.setproctitle(title)
    except ImportError:  # an optional nicety: never a reason not to run
        pass
    threading.current_thread().name = title
    return title


def _pdeathsig(sig: int) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def die_with_parent(
    parent_pid: int,
    *,
    pdeathsig: bool = True,
    what: str = "process",
    grace_s: float = ORPHAN_GRACE_S,
) -> threading.Thread:
    """End this process soon after ``parent_pid`` (its launcher) dies: SIGTERM to itself,
    then a hard exit after ``grace_s``. Call it first thing in the child; returns the watch
    thread. ``pdeathsig``: also ask the kernel (Linux) for SIGTERM on the parent's death."""
    if pdeathsig:
        _pdeathsig(signal.SIGTERM)
    th = threading.Thread(
        target=_watch, args=(parent_pid, what, grace_s), daemon=True, name="parent-watch"
    )
    th.start()
    return th


def _watch(parent_pid: int, what: str, grace_s: float) -> None:
    while os.getppid() == parent_pid:  # (checked after prctl: a parent gone before is seen)
        time.sleep(WATCH_EVERY_S)
    msg = f"{what}: the launcher (pid {parent_pid}) is gone; stopping (a learner checkpoints first)"
    log.warning(msg)
    print(f"ddfg: {msg}", file=sys.stderr, flush=True)
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(grace_s)
    print(
        f"ddfg: {what}: still running {grace_s:.0f}s after its launcher died; exiting",
        file=sys.stderr,
        flush=True,
    )
    os._exit(1)


# ---------------------------------------------------------------- a reaper for what the
# launcher cannot tie to itself (a local Ray instance: its agents are raylet's children and
# outlive a SIGKILLed driver by about a minute otherwise)


def _proc_table() -> dict[int, tuple[int, str]]:
    """{pid: (ppid, start time)} of the live processes (Linux /proc)."""
    out = {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat") as f:
                rest = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if rest[0] not in ("Z", "X"):
            out[int(name)] = (int(rest[1]), rest[19])
    return out


def descendants(pid: int, table: dict[int, tuple[int, str]] | None = None) -> dict[int, str]:
    """{pid: start time} of every live descendant of ``pid``."""
    table = _proc_table() if table is None else table
    kids: dict[int, list[int]] = {}
    for p, (pp, _) in table.items():
        kids.setdefault(pp, []).append(p)
    out, todo = {}, [pid]
    while todo:
        for c in kids.get(todo.pop(), []):
            out[c] = table[c][1]
            todo.append(c)
    return out


def holders(root: str, table: dict[int, tuple[int, str]] | None = None) -> dict[int, str]:
    """{pid: start time} of the live processes that name ``root`` in their command line or
    hold an open file under it (those of other users are not readable: skipped)."""
    table = _proc_table() if table is None else table
    root = root.rstrip("/")
    needle = root.encode()
    out = {}
    for p, (_, start) in table.items():
        try:
            with open(f"/proc/{p}/cmdline", "rb") as f:
                if needle in f.read():
                    out[p] = start
                    continue
            fds = os.listdir(f"/proc/{p}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                link = os.readlink(f"/proc/{p}/fd/{fd}")
            except OSError:
                continue
            if link == root or link.startswith(root + "/"):
                out[p] = start
                break
    return out


def _reaper_main(
    parent_pid: int,
    what: str,
    every_s: float = 0.5,
    grace_s: float = 3.0,
    also_under: str | None = None,
):
    """Snapshot the descendants of ``parent_pid`` while it lives; once it is gone (this
    process re-parented), SIGTERM them, then SIGKILL what is left after ``grace_s``. A pid
    is only signalled while its start time is still the one seen (no reused pids).
    ``also_under``: a directory only the parent's processes use (a local Ray instance's
    session dir); once the parent is gone, whatever names it or holds a file in it is
    theirs too, however it was orphaned (a Ray agent whose spawner died before a
    snapshot saw it)."""
    set_title("reaper", what)
    me = os.getpid()
    seen: dict[int, str] = {}
    while os.getppid() == parent_pid:
        seen = {p: t for p, t in descendants(parent_pid).items() if p != me}
        time.sleep(every_s)

    def still(p: int) -> bool:
        row = _proc_table().get(p)
        return row is not None and row[1] == seen[p]

    def adopt() -> None:
        # what the seen processes started since the last snapshot (Ray's raylet spawns
        # workers and agents as its driver dies): theirs too, while their parent lives
        table = _proc_table()
        if also_under:
            seen.update((p, t) for p, t in holders(also_under, table).items() if p != me)
        for p in list(seen):
            if p in table and table[p][1] == seen[p]:
                seen.update((c, t) for c, t in descendants(p, table).items() if c != me)

    def signal_all(sig: int) -> None:
        for p in [p for p in seen if still(p)]:
            try:
                os.kill(p, sig)
            except ProcessLookupError:
                pass

    for sig, wait in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 0.0)):
        adopt()
        signal_all(sig)
        deadline = time.monotonic() + wait
        next_sweep = time.monotonic() + every_s
        while time.monotonic() < deadline and any(still(p) for p in seen):
            if time.monotonic() >= next_sweep:  # born during the grace: signalled too
                adopt()
                signal_all(sig)  # again to the others: harmless
                next_sweep = time.monotonic() + every_s
            time.sleep(0.1)


def start_reaper(what: str, also_under: str | None = None):
    """A separate process that ends whatever this process started, should this process
    die without cleaning up (Linux); with ``also_under``, also whatever uses that directory
    then (see ``_reaper_main``). Returns its Popen; ``kill()`` it after a clean end."""
    import subprocess

    if not sys.platform.startswith("linux"):
        return None
    code = (
        "from launch.lifecycle import _reaper_main; "
        f"_reaper_main({os.getpid()}, {what!r}, also_under={also_under!r})"
    )
    return subprocess.Popen(
        [sys.executable, "-c", code],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        start_new_session=True,
    )


# --- ports and signals, for the services' main processes ---


def _bindable(host: str, port: int) -> OSError | None:
    # SO_REUSEADDR as servers (Zenoh, http.server) use it: the TIME_WAIT connections a
    # previous run leaves for a minute must not count as "in use", a listener must
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
            s.listen(1)
        except OSError as e:
            return e
    return None


def stop_on_signals() -> threading.Event:
    """An event set by SIGTERM/SIGINT, for a child process's main loop to stop cleanly.

    The launcher starts children with both signals blocked (see ``ProcessLauncher``): one
    that arrived before the handlers existed is delivered now and still ends in a clean stop.
    """
    stop = threading.Event()

    def handler(signum, frame):
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    return stop


def check_port_free(endpoint: str | None) -> None:
    """``tcp/HOST:PORT`` (or ``tls/``) must be bindable here; else a clear error naming it."""
    if not endpoint or not endpoint.startswith(("tcp/", "tls/")):
        return
    host, _, port = endpoint[4:].rpartition(":")
    e = _bindable(host or "127.0.0.1", int(port))
    if e is not None:
        raise C.ConfigError(
            f"transport.listen {endpoint}: port {port} is in use or not "
            f"bindable ({e.strerror}); choose another port"
        ) from None


def check_ports(cfg: C.Config) -> None:
    """The learner's ports (``transport.listen``, ``metrics.port``) are free, or a clear
    ConfigError naming the one that is not: before anything starts, not after a timeout."""
    check_port_free(cfg.transport.listen)
    check_metrics_port(cfg)


def check_metrics_port(cfg: C.Config) -> None:
    """``metrics.port`` (0: none) is free, or a ConfigError naming it."""
    port = cfg.metrics.port
    if port:
        e = _bindable(metrics_addr(cfg), port)
        if e is not None:
            raise C.ConfigError(
                f"metrics.port {port} on {metrics_addr(cfg)} is in use or not "
                f"bindable ({e.strerror}); choose another port (0: none)"
            )
