"""The learner as a service on Zenoh (``ddfg learner``).

Subscriber callbacks only enqueue payload bytes into a bounded queue (a full queue or an
oversized payload drops and counts); the main thread validates and inserts them (``Ingest``),
trains at the paper's update-to-data ratio (``LearnerLoop.train``), publishes weights with
congestion control BLOCK after every round and serves the latest on ``weights/latest``,
evaluates, checkpoints, exports Prometheus metrics (with the per-actor families of
``learner.metrics.ActorCollector``), and tracks the actors' liveliness tokens.

A new run writes its step-0 checkpoint at once, so a run killed at any moment resumes; a
resumed run writes a ``"resumed": true`` line to metrics.jsonl with the restored counters.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable

import numpy as np

from ddfg import config as C
from learner import state as st
from learner.ingest import QUEUE_FULL
from learner.loop import LearnerLoop
from learner.metrics import LearnerMetrics, metrics_addr
from protocol import Control, Status, encode, keys
from protocol.errors import TOO_LARGE
from protocol.transport import ZenohTransport

log = logging.getLogger("ddfg.learner")

QUEUE_EPISODES = 256  # bounded ingest queue (episodes); beyond it payloads are dropped


def learner_transport(cfg: C.Config) -> ZenohTransport:
    """Listen on ``transport.listen`` (processes/ray) and/or connect to a router (compose)."""
    t = cfg.transport
    return ZenohTransport(
        mode="peer",
        listen=t.listen or (),
        connect=t.connect if not t.listen else (),
        user=t.user if not t.listen else None,
        password=t.password if not t.listen else None,
        dictionary_file=t.dictionary_file,
        tls=t.tls or None,
        connect_deadline_s=t.connect_deadline_s,
    )


class LearnerService:
    def __init__(
        self,
        cfg: C.Config,
        *,
        resume: bool,
        transport=None,
        stop: threading.Event | None = None,
        stop_actors_on_interrupt: bool = True,
        progress: Callable[[dict], None] | None = None,
    ):
        """``progress``: called about once a second with ``progress_report()`` (the
        launcher's progress line). ``stop_actors_on_interrupt``: when ``stop`` ends the
        service before the budget, tell the actors to stop too (Ray: the driver owns the
        run). Off for a standalone ``ddfg learner``: a restarted learner (compose, a
        cluster) resumes the run, so its actors only pause ("interrupted") and pick up its
        weights when it is back."""
        self.cfg = cfg
        self.stop_actors_on_interrupt = stop_actors_on_interrupt
        self.progress = progress
        self.stop = stop or threading.Event()
        self.metrics = LearnerMetrics()
        self.transport = transport if transport is not None else learner_transport(cfg)
        self.queue: queue.Queue[bytes] = queue.Queue(maxsize=QUEUE_EPISODES)
        self.actors: set[str] = set()
        self._lock = threading.Lock()
        self._http, self._handles, self._serving, self._last_status = None, [], False, 0.0
        from ddfg.envs.registry import env_spec

        rp = cfg.replay
        self.loop = LearnerLoop(
            cfg,
            env_spec(cfg),
            resume=resume,
            publish=self._publish,
            metrics=self.metrics,
            max_pending=4 * rp.update_every_episodes + QUEUE_EPISODES,
        )
        self.run = cfg.run.id
        self.metrics.register_actors(self.loop.ingest)
        self.metrics.register_replay(self.loop)
        lr = self.loop.learner
        self.metrics.weights_version.set(lr.version)  # a resumed run's, before any update
        if self.loop.resumed_from is not None:
            log.info(
                "resumed %s at env_steps=%d updates=%d version=%d",
                self.loop.resumed_from,
                lr.env_steps,
                lr.updates,
                lr.version,
            )
            # (with replay.persist, the replay may hold episodes newer than the checkpoint)
            self.loop.record({"resumed": True, **st.replay_status(lr.q_replay, self.loop.store)})
        else:
            self.loop.save()  # a run killed before its first periodic checkpoint still resumes

    # --- callbacks: enqueue only ---

    def _on_episode(self, key: str, data: bytes) -> None:
        # the size cap before the queue: 256 oversized payloads must not pin gigabytes
        if len(data) > self.loop.ingest.max_bytes:
            self.loop.ingest.reject(TOO_LARGE, f"{len(data)} bytes on {key}")
            return
        try:
            self.queue.put_nowait(data)
        except queue.Full:
            self.loop.ingest.reject(QUEUE_FULL, "ingest queue full")

    def _on_alive(self, key: str, alive: bool) -> None:
        try:
            _, role, ident = keys.parse_alive(key)
        except ValueError:
            return
        if role != "actor":
            return
        with self._lock:
            (self.actors.add if alive else self.actors.discard)(ident)
            n = len(self.actors)
        self.metrics.actors_alive.set(n)

    def _publish(self, data: bytes) -> None:
        self.transport.put(keys.weights(self.run), data, block=True)

    # --- main loop ---

    def serve(self) -> dict:
        """Serve until the budget is spent or ``stop`` is set; returns the last eval record."""
        try:
            self.start()
            while not self.stop.is_set() and self.poll():
                pass
        finally:
            self.finish()
        return self.loop.last_eval

    def start(self) -> None:
        """Metrics endpoint, subscriptions, the weights queryable and our liveliness token;
        then announce the starting weights (actors already waiting get them at once)."""
        cfg, t = self.cfg, self.transport
        if cfg.metrics.port:
            self._http = self.metrics.serve(cfg.metrics.port, addr=metrics_addr(cfg))
        self._handles += [
            t.declare_queryable(keys.weights_latest(self.run), lambda: self.loop.latest_weights),
            t.subscribe(keys.episodes_all(self.run), self._on_episode),
            t.watch_liveliness(keys.alive_all(self.run), self._on_alive),
            t.liveliness_token(keys.alive(self.run, "learner", "0")),
        ]
        self._serving = True
        self._publish(self.loop.latest_weights)

    def poll(self, timeout_s: float = 0.05, *, drain: bool = False) -> bool:
        """``_poll``; a write that fails (a full disk) stops the run with one line
        (``StateWriteError``), the last good checkpoint kept."""
        try:
            self.loop.check_writes()
            return self._poll(timeout_s, drain=drain)
        except OSError as e:
            if not st.is_write_failure(e):
                raise
            raise self.loop.fail(e) from None

    def _poll(self, timeout_s: float, *, drain: bool) -> bool:
        """One pass of the loop: evaluate when due; unless the budget is spent, take one
        queued episode (waiting up to ``timeout_s``), or with ``drain`` every queued one
        until the budget is reached, then train as the update-to-data ratio allows;
        checkpoint and report status. False once the budget is spent.

        The service takes one episode a pass: evaluation (a thread) and the status are
        looked at between rounds, not only after a burst of rounds. Local mode drains:
        every episode of the actor's step is in the replay before its rounds."""
        self.loop.maybe_eval()
        if self.loop.done():
            return False
        try:
            data = self.queue.get(timeout=timeout_s) if timeout_s > 0 else self.queue.get_nowait()
        except queue.Empty:
            data = None
        took = data is not None
        while data is not None:
            self.loop.ingest.accept(data)
            if not drain or self.loop.done():
                break  # (the budget is spent: what is still queued is surplus)
            try:
                data = self.queue.get_nowait()
            except queue.Empty:
                data = None
        if took:
            self.loop.train()
        self.loop.maybe_checkpoint()
        now = time.monotonic()
        if now - self._last_status >= 1.0:
            self._last_status = now
            self._status("running")
            if self.progress is not None:
                self.progress(self.progress_report())
        return True

    def finish(self) -> None:
        """Say how the run ends (stopping, or interrupted: actors wait for a learner to come
        back), then checkpoint, final record and curve, and close everything opened."""
        t = self.transport
        try:
            # (no session, no goodbye: a put would retry opening it for the whole deadline)
            if self._serving and not (self.loop.done() or self.stop_actors_on_interrupt):
                self._status("interrupted")
                log.info(
                    "interrupted at env_steps=%d version=%d: actors pause until a learner is back",
                    self.loop.learner.env_steps,
                    self.loop.learner.version,
                )
            elif self._serving:  # the run is over: every actor stops
                self._status("stopping")
                try:
                    t.put(
                        keys.control(self.run),
                        encode(Control(run=self.run, sender="learner", command="stop")),
                        block=True,
                    )
                except Exception as e:  # the transport may already be gone
                    log.warning("could not broadcast stop: %s", e)
        finally:
            self._serving = False
            try:
                self.loop.close()
            finally:
                for h in self._handles:
                    h.close()
                self._handles = []
                if self._http is not None:
                    self._http[0].shutdown()
                    self._http[0].server_close()
                    self._http = None

    def progress_report(self) -> dict:
        """Counters, the last test return (None before the first evaluation), actors
        alive and the median policy lag (versions) of the latest episodes."""
        lr, lags = self.loop.learner, self.loop.ingest.recent_lags
        with self._lock:
            alive = len(self.actors)
        return {
            "env_steps": lr.env_steps,
            "episodes": lr.episodes,
            "updates": lr.updates,
            "version": lr.version,
            "test_return": self.loop.last_eval.get("test_return_mean"),
            "actors_alive": alive,
            "policy_lag": float(np.median(lags)) if lags else None,
        }

    def _status(self, state: str) -> None:
        lr = self.loop.learner
        msg = Status(
            run=self.run, sender="learner", env_steps=lr.env_steps, version=lr.version, state=state
        )
        try:
            self.transport.put(keys.status(self.run), encode(msg), block=False)
        except Exception as e:
            log.debug("status put failed: %s", e)


def run_learner(
    cfg: C.Config,
    *,
    resume: bool,
    progress: Callable[[dict], None] | None = None,
    stop: threading.Event | None = None,
) -> dict:
    """Serve the learner until done or ``stop`` is set (the launcher sets it on SIGTERM/SIGINT:
    a clean stop, checkpoint kept)."""
    import torch

    # oversubscribed OpenMP threads spin against the actors' cores: use what the run says
    torch.set_num_threads(cfg.run.torch_threads)
    stop = stop if stop is not None else threading.Event()
    with learner_transport(cfg) as transport:
        svc = LearnerService(
            cfg,
            resume=resume,
            transport=transport,
            stop=stop,
            stop_actors_on_interrupt=False,
            progress=progress,
        )
        return svc.serve()
