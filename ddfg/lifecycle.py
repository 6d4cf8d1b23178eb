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
import sys
import threading
import time

log = logging.getLogger("ddfg.lifecycle")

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


def die_with_parent(parent_pid: int, *, pdeathsig: bool = True, what: str = "process",
                    grace_s: float = ORPHAN_GRACE_S) -> threading.Thread:
    """End this process soon after ``parent_pid`` (its launcher) dies: SIGTERM to itself,
    then a hard exit after ``grace_s``. Call it first thing in the child; returns the watch
    thread. ``pdeathsig``: also ask the kernel (Linux) for SIGTERM on the parent's death."""
    if pdeathsig:
        _pdeathsig(signal.SIGTERM)
    th = threading.Thread(target=_watch, args=(parent_pid, what, grace_s), daemon=True,
                          name="parent-watch")
    th.start()
    return th


def _watch(parent_pid: int, what: str, grace_s: float) -> None:
    while os.getppid() == parent_pid:  # (checked after prctl: a parent gone before is seen)
        time.sleep(WATCH_EVERY_S)
    msg = (f"{what}: the launcher (pid {parent_pid}) is gone; stopping (a learner "
           "checkpoints first)")
    log.warning(msg)
    print(f"ddfg: {msg}", file=sys.stderr, flush=True)
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(grace_s)
    print(f"ddfg: {what}: still running {grace_s:.0f}s after its launcher died; exiting",
          file=sys.stderr, flush=True)
    os._exit(1)
