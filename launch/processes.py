"""Launchers: ``run.mode=processes`` (a learner and ``run.num_actors`` actor processes on
loopback) and ``run.mode=ray``. All wiring between the service's processes lives here.

Processes start with ``spawn`` (a Zenoh session does not survive ``fork``) and open their
sessions in the final process. Each child is titled ``ddfg learner run=ID`` /
``ddfg actor K run=ID`` and dies with the launcher however the launcher died
(``launch.lifecycle``). A dead actor is restarted with exponential backoff and a new
incarnation; a learner killed by a signal (SIGKILL, the OOM killer) is restarted from its
latest checkpoint, with backoff, up to ``run.learner_restarts`` times, while the actors
pause (as under compose); a learner that fails by itself (a bad config, a port in use) is
not. The learner ending (step budget) or Ctrl-C stops everything, and every child is
joined or killed before we return, so no process or port outlives the run. Children start
with SIGINT/SIGTERM blocked and unblock them once their handlers are in place, so a Ctrl-C
during start-up still ends in a clean stop (and a checkpoint). The learner reports its
progress through a queue to the launcher's progress line (``launch.progress``).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable

from ddfg import config as C
from launch import lifecycle

log = logging.getLogger("ddfg.launch")  # the logger name users filter on


def _learner_main(
    cfg_dict: dict, resume: bool, progress: Callable[[dict], None] | None = None
) -> None:
    from learner.service import run_learner

    _quiet_logging()
    try:
        cfg = C.from_dict(cfg_dict)
        stop = lifecycle.stop_on_signals()  # SIGTERM/SIGINT: a clean stop, checkpoint kept
        lifecycle.check_ports(cfg)
        run_learner(cfg, resume=resume, progress=progress, stop=stop)
    except (ValueError, OSError) as e:  # a config, checkpoint or port the learner refuses:
        print(f"ddfg: error: learner: {e}", file=sys.stderr, flush=True)  # one line, once
        sys.exit(1)


def _actor_main(cfg_dict: dict, actor_id: int, incarnation: int) -> None:
    from actors.service import run_actor

    _quiet_logging()
    cfg = C.from_dict(cfg_dict)
    cfg.run.progress = False
    run_actor(cfg, actor_id, incarnation, stop=lifecycle.stop_on_signals())


def _child_main(
    title: tuple, parent_pid: int, pdeathsig: bool, target, args: tuple, progress_q=None
) -> None:
    """Every child's entry: its title, its tie to the launcher, then ``target(*args)``
    (a learner target also gets ``progress=``, feeding ``progress_q``)."""
    what = lifecycle.set_title(*title)
    lifecycle.die_with_parent(parent_pid, pdeathsig=pdeathsig, what=what)
    if progress_q is None:
        target(*args)
        return
    progress_q.cancel_join_thread()  # exiting never waits for the launcher to read

    def report(p: dict) -> None:
        try:
            progress_q.put_nowait(p)
        except queue.Full:  # the launcher is busy: a later report replaces this one
            pass

    target(*args, progress=report)


def _quiet_logging() -> None:
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(message)s")


def _start(p: mp.Process) -> None:
    """Start ``p`` with SIGINT/SIGTERM blocked, a mask it inherits through spawn's exec (the
    child unblocks them once its handlers are in place). Here they wait until ``p.start()``
    is done: a Ctrl-C in the middle would leave a child without its start-up data, or one
    that ``stop`` does not know of. (Blocking alone is not enough here: the kernel hands a
    process-wide signal to any thread that does not block it, and Python then runs the
    handler in the main thread anyway.)"""
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()  # (its start unblocks both signals: get it over first)
    sigs = (signal.SIGINT, signal.SIGTERM)
    pending: list[int] = []
    handlers = {}
    if threading.current_thread() is threading.main_thread():
        handlers = {s: signal.signal(s, lambda signum, frame: pending.append(signum)) for s in sigs}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    try:
        p.start()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for s, h in handlers.items():
            signal.signal(s, h)
        for s in dict.fromkeys(pending):
            signal.raise_signal(s)  # now, to the handler that was deferred


def learner_config(cfg: C.Config) -> dict:
    return cfg.to_dict()


def actor_config(cfg: C.Config) -> dict:
    d = cfg.to_dict()
    d["transport"]["connect"] = cfg.transport.connect or cfg.transport.listen
    return d


class ProcessLauncher:
    """Supervises one learner and ``run.num_actors`` actors (restarting dead actors).
    Not thread-safe: call ``wait``/``supervise_once`` and ``stop`` from one thread (two
    threads reaping the same child race, and ``stop`` would then kill a reaped pid)."""

    def __init__(
        self,
        cfg: C.Config,
        *,
        resume: bool,
        backoff_s: float = 1.0,
        max_backoff_s: float = 30.0,
        learner_target=_learner_main,
        actor_target=_actor_main,
        progress: Callable[[dict], None] | None = None,
    ):
        """``learner_target(cfg_dict, resume, progress=None)`` and ``actor_target(cfg_dict,
        actor_id, incarnation)``: the children's entry points (module-level, for spawn);
        the benchmarks pass instrumented ones. ``progress``: called in ``wait`` with each
        of the learner's progress reports."""
        self.cfg, self.resume = cfg, resume
        self.learner_target, self.actor_target = learner_target, actor_target
        self.ctx = mp.get_context("spawn")
        self.backoff_s, self.max_backoff_s = backoff_s, max_backoff_s
        self.progress = progress
        self.progress_q = self.ctx.Queue(maxsize=64) if progress is not None else None
        self.learner: mp.Process | None = None
        self.learner_restarts = 0  # restarts after a signal death, this run
        self.learner_next_start: float | None = None
        self.learner_exitcodes: list[int] = []
        self.actors: dict[int, mp.Process] = {}
        self.incarnations: dict[int, int] = {}
        self.restarts: dict[int, int] = {}
        self.next_start: dict[int, float] = {}
        self.started: dict[int, float] = {}

    def start(self) -> None:
        lifecycle.check_ports(self.cfg)
        self._start_learner(self.resume)
        for i in range(self.cfg.run.num_actors):
            self.incarnations[i] = -1
            self._start_actor(i)

    def _child(self, name: str, title: tuple, target, args: tuple, progress_q=None):
        # the parent-death signal fires when the forking *thread* ends: main thread only
        pdeathsig = threading.current_thread() is threading.main_thread()
        return self.ctx.Process(
            target=_child_main,
            name=name,
            args=(title, os.getpid(), pdeathsig, target, args, progress_q),
        )

    def _start_learner(self, resume: bool) -> None:
        self.learner = self._child(
            "ddfg-learner",
            ("learner", self.cfg.run.id),
            self.learner_target,
            (learner_config(self.cfg), resume),
            self.progress_q,
        )
        self.learner_started = time.monotonic()
        _start(self.learner)

    def _start_actor(self, i: int) -> None:
        self.incarnations[i] += 1
        p = self._child(
            f"ddfg-actor-{i}",
            ("actor", self.cfg.run.id, i),
            self.actor_target,
            (actor_config(self.cfg), i, self.incarnations[i]),
        )
        self.actors[i] = p
        self.started[i] = time.monotonic()
        _start(p)

    def supervise_once(self) -> None:
        """Restart actors that died while the run goes on (backoff doubles per restart)."""
        now = time.monotonic()
        for i, p in list(self.actors.items()):
            # exit code 0: the actor was told to stop (the run is ending); not a crash
            if p.is_alive() or p.exitcode == 0:
                continue
            if i not in self.next_start:
                if now - self.started.get(i, now) > 2 * self.max_backoff_s:
                    self.restarts[i] = 0  # it ran a good while: a new crash starts afresh
                n = self.restarts.get(i, 0)
                delay = min(self.backoff_s * 2**n, self.max_backoff_s)
                self.restarts[i] = n + 1
                self.next_start[i] = now + delay
                log.warning("actor %d exited (code %s); restarting in %.1fs", i, p.exitcode, delay)
            elif now >= self.next_start[i]:  # (not pop: that re-arms a longer backoff)
                del self.next_start[i]
                p.join()
                self._start_actor(i)

    def supervise_learner(self) -> bool:
        """Restart a learner that a signal killed (from its checkpoint, after a backoff that
        doubles per restart, at most ``run.learner_restarts`` times); True while the run
        goes on (the learner is alive or is to be restarted)."""
        assert self.learner is not None
        if self.learner.is_alive():
            return True
        now = time.monotonic()
        if self.learner_next_start is None:
            code = self.learner.exitcode
            self.learner_exitcodes.append(code)
            # >= 0: it ended by itself (budget, clean stop, an error at start): not a crash
            limit = self.cfg.run.learner_restarts
            if code is None or code >= 0 or self.learner_restarts >= limit:
                if code is not None and code < 0:
                    log.error(
                        "learner killed by signal %d; not restarting (%d of "
                        "run.learner_restarts=%d used)",
                        -code,
                        self.learner_restarts,
                        limit,
                    )
                return False
            delay = min(self.backoff_s * 2**self.learner_restarts, self.max_backoff_s)
            self.learner_restarts += 1
            self.learner_next_start = now + delay
            log.warning(
                "learner killed by signal %d; restarting from its checkpoint in "
                "%.1fs (restart %d of %d); actors pause meanwhile",
                -code,
                delay,
                self.learner_restarts,
                limit,
            )
            print(
                f"ddfg: the learner was killed by signal {-code}; restarting it from its "
                f"checkpoint in {delay:.1f}s ({self.learner_restarts}/{limit})",
                file=sys.stderr,
                flush=True,
            )
        elif now >= self.learner_next_start:
            self.learner_next_start = None
            self.learner.join()
            self._start_learner(resume=True)
        return True

    def _drain_progress(self) -> None:
        if self.progress_q is None:
            return
        last = None
        try:
            while True:
                last = self.progress_q.get_nowait()
        except (queue.Empty, OSError, EOFError):
            pass
        if last is not None:
            self.progress(last)

    def wait(self) -> int:
        """Until the learner has exited for good (restarts included); returns its code."""
        assert self.learner is not None
        while self.supervise_learner():
            self.supervise_once()
            self._drain_progress()
            self.learner.join(timeout=0.2)
        self._drain_progress()
        code = self.learner.exitcode or 0
        return 128 - code if code < 0 else code  # killed by signal N: 128 + N, as shells say

    def stop(self, timeout_s: float = 60.0, actor_timeout_s: float = 5.0) -> None:
        """SIGTERM everyone (the learner checkpoints), then kill what remains. Actors get
        less time: they keep no state, and one still retrying its connection to a learner
        that is gone would only hold the shutdown up."""
        # (a process whose start was interrupted has no pid: nothing to stop)
        procs = [
            p for p in [self.learner, *self.actors.values()] if p is not None and p.pid is not None
        ]
        for p in procs:
            if p.is_alive():
                p.terminate()
        now = time.monotonic()
        deadline, actor_deadline = now + timeout_s, now + actor_timeout_s
        for p in procs:
            end = deadline if p is self.learner else actor_deadline
            p.join(timeout=max(0.1, end - time.monotonic()))
        for p in procs:
            if p.is_alive():
                log.warning("%s did not stop; killing it", p.name)
                p.kill()
                p.join(timeout=5)


def progress_line(cfg: C.Config, initial: int = 0, actors: int | None = None):
    """The launcher's progress line for ``cfg`` (None with ``run.progress=false``)."""
    if not cfg.run.progress:
        return None
    from launch.progress import ProgressLine

    actors = cfg.run.num_actors if actors is None else actors
    return ProgressLine(
        cfg.run.total_env_steps,
        initial=initial,
        actors=actors,
        desc=f"{cfg.algo.name}/{cfg.env.name} {cfg.run.id}",
    )


def initial_env_steps(cfg: C.Config, resume: bool = True) -> int:
    """The run's env-step count as its metrics.jsonl last says (0 for a new run)."""
    from pathlib import Path

    path = Path(cfg.run.dir) / "metrics.jsonl"
    if not resume or not path.exists():
        return 0
    from ddfg.records import read_jsonl

    return max((int(r.get("env_steps", 0)) for r in read_jsonl(path)), default=0)


def close_line(bar, cfg: C.Config) -> None:
    """Bring the line to the run's final count (the learner's last report may predate it)."""
    if bar is not None:
        bar.update({"env_steps": initial_env_steps(cfg)})
        bar.close()


def train_processes(cfg: C.Config, *, resume: bool) -> int:
    lifecycle.set_title("train", cfg.run.id)
    bar = progress_line(cfg, initial_env_steps(cfg, resume))
    launcher = ProcessLauncher(cfg, resume=resume, progress=bar.update if bar is not None else None)
    # Ctrl-C reaches the whole process group; the children stop themselves on SIGINT.
    # SIGTERM to the launcher alone must also stop the children: make it an exception.
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def on_term(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    try:
        launcher.start()
        code = launcher.wait()
    except KeyboardInterrupt:
        code = 130
    finally:
        # a second Ctrl-C or SIGTERM must not abort the shutdown and orphan the children
        for s in old:
            signal.signal(s, signal.SIG_IGN)
        launcher.stop()
        close_line(bar, cfg)
        for s, h in old.items():
            signal.signal(s, h)
    return code
