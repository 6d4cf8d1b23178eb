"""An actor as a process on Zenoh (``ddfg actor``).

Connects to the learner (or router), pulls the latest weights from ``weights/latest``
before its first step, then steps its batched envs with one torch thread, streams each
finished episode (BLOCK), applies newly published weights between steps, holds a
liveliness token and puts its stats (the first right after the initial weights, the last
when it stops: they carry the weights version it acts with). Stops on the learner's stop
control message, on SIGTERM/SIGINT, or when the learner says it is stopping (the run is
over); a learner that says "interrupted" (its process is going away early, e.g. a
``docker compose restart learner``) only pauses it, as below.

A learner that dies (its liveliness token goes) pauses the actor instead of streaming into
the void; when a learner comes back (resumed from a checkpoint, possibly at an older weights
version) the actor pulls its weights again and rebases its flow control on them. If no
learner of our run answers but a learner of another run does, the actor fails with an error
naming both run ids.
"""

from __future__ import annotations

import logging
import os
import threading
import time

import torch

from actors.sync import apply_weights, decode_weights, episode_bytes, expected_shapes
from ddfg import config as C
from protocol import Control, ProtocolError, Stats, Status, decode, encode, keys
from protocol.errors import BAD_SHAPE, SPEC
from protocol.transport import ZenohTransport

log = logging.getLogger("ddfg.actor")

# flow control yields when the learner has taken no episode for this long (at least
# STARVED_S, and STARVED_ROUNDS of its recent rounds: a learner whose round takes longer
# than STARVED_S is busy, not starved, and flooding it only fills and drops its queue)
STARVED_S = 5.0
STARVED_ROUNDS = 3.0


def actor_transport(cfg: C.Config) -> ZenohTransport:
    t = cfg.transport
    endpoint = t.connect or t.listen
    if not endpoint:
        raise C.ConfigError("an actor needs transport.connect (or transport.listen)")
    return ZenohTransport(
        mode="client",
        connect=endpoint,
        user=t.user,
        password=t.password,
        tls=t.tls or None,
        connect_deadline_s=t.connect_deadline_s,
    )


class ActorService:
    def __init__(
        self,
        cfg: C.Config,
        actor_id: int,
        incarnation: int,
        transport,
        stop: threading.Event | None = None,
        *,
        flow_control: bool = True,
    ):
        """``flow_control``: pause while ahead of our share of what the learner used (off
        in local mode, where the learner takes every episode between two steps)."""
        from ddfg.algos import acting_policy
        from ddfg.envs.registry import env_spec
        from ddfg.rollout import make_actor

        self.cfg, self.actor_id, self.incarnation = cfg, actor_id, incarnation
        self.transport = transport
        self.stop = stop or threading.Event()
        self._wake = threading.Event()  # set by new weights (and stop) to end a pause
        self.run = cfg.run.id
        self.sender = f"actor/{actor_id}"
        self.flow_control = flow_control
        # inference-only: the family's acting network alone (no learner side); its random
        # init is replaced by the learner's weights, so it leaves the global RNG alone
        with torch.random.fork_rng():
            policy = acting_policy(cfg, env_spec(cfg))
        self.worker = make_actor(cfg, policy, actor_id=actor_id, incarnation=incarnation)
        self.expected = expected_shapes(policy)
        self._latest: bytes | None = None
        self._lock = threading.Lock()
        self.applied_versions: list[int] = []
        self.rejected_weights = 0
        # flow control: stay a little ahead of our share of what the learner took (enough
        # that, together, the actors always have its next round's episodes ready)
        self.actors_alive: set[str] = set()
        self.learner_steps: int | None = None
        self.base_steps = 0
        self.sent_steps = 0
        self.limit = self.worker.env.episode_limit
        self.update_every = cfg.replay.update_every_episodes
        self._rebase = False
        self._progress_t = time.monotonic()  # when the learner's env steps last moved
        self._round_s: float | None = None  # recent time between two such moves (EMA)
        # the learner's liveliness: None until its token is first seen
        self.learner_alive: bool | None = None
        self._learner_joined = threading.Event()  # a learner (re)appeared: pull its weights
        self._learner_runs: set[str] = set()  # runs with a learner reachable from here
        self._returns: list[float] = []  # the last 20 episode returns (stats)
        self._t0, self._steps0 = time.monotonic(), 0
        self._handles: list = []
        self._started = False
        self._last_stats = float("-inf")
        self._key = keys.episodes(self.run, actor_id)

    def _on_weights(self, key: str, data: bytes) -> None:
        with self._lock:  # keep only the newest; decoding happens between steps
            self._latest = data
        self._wake.set()  # a paused actor applies them at once, not at its next poll

    def _on_control(self, key: str, data: bytes) -> None:
        try:
            msg = decode(data, run=self.run, expect=(Control, Status))
        except ProtocolError:
            return
        if isinstance(msg, Control) and msg.command == "stop":
            self.stop.set()
        if isinstance(msg, Status) and msg.state == "stopping":
            self.stop.set()

    def _apply(self, data: bytes, *, fresh_learner: bool = False) -> bool:
        """Apply published weights unless older than ours. ``fresh_learner``: they come from
        a learner that (re)started, possibly resumed at an older version: take them anyway
        (else we would wait for it to outgrow the dead one while it waits for our episodes)."""
        w = decode_weights(data, self.run, self.expected)  # ProtocolError: see callers
        if w.version < self.worker.weights_version and not fresh_learner:
            return False
        apply_weights(self.worker, w)
        self.applied_versions.append(int(w.version))
        if fresh_learner or self.learner_steps is None or w.env_steps < self.learner_steps:
            # first weights, or a learner that restarted from an older checkpoint: rebase
            self.base_steps, self.sent_steps = int(w.env_steps), 0
        self._note_learner_steps(int(w.env_steps), time.monotonic())
        return True

    def _note_learner_steps(self, env_steps: int, now: float) -> None:
        """The learner's env steps as its weights say: when they move, and how often."""
        if env_steps != self.learner_steps:
            if self.learner_steps is not None:
                dt = now - self._progress_t
                ema = self._round_s
                self._round_s = dt if ema is None else 0.8 * ema + 0.2 * dt
            self._progress_t = now
        self.learner_steps = env_steps

    def starved_after(self) -> float:
        """Seconds without the learner's env steps moving after which it counts as starved."""
        return max(STARVED_S, STARVED_ROUNDS * (self._round_s or 0.0))

    def _apply_published(self, data: bytes) -> None:
        try:
            self._apply(data)
        except ProtocolError as e:
            self.rejected_weights += 1
            log.warning("actor %d: rejected weights (%s)", self.actor_id, e)

    def _resync(self) -> None:
        """A learner (re)joined: take its current weights, whatever their version."""
        data = self.transport.get(keys.weights_latest(self.run), timeout_s=2.0)
        if data is None:
            self._learner_joined.set()  # not serving yet: try again next step
            return
        try:
            if self._apply(data, fresh_learner=True):
                log.info(
                    "actor %d: the learner is back; weights version %d",
                    self.actor_id,
                    self.worker.weights_version,
                )
        except ProtocolError as e:
            self.rejected_weights += 1
            log.warning("actor %d: rejected weights (%s)", self.actor_id, e)

    def _on_alive(self, key: str, alive: bool) -> None:
        try:
            _, role, ident = keys.parse_alive(key)
        except ValueError:
            return
        if role == "actor":
            with self._lock:
                before = len(self.actors_alive)
                (self.actors_alive.add if alive else self.actors_alive.discard)(ident)
                # shares change with the number of actors: start counting afresh, or a
                # survivor's surplus from the gap would hold it back against a newcomer
                # that holds back too (nobody sends)
                self._rebase = self._rebase or len(self.actors_alive) != before
        elif role == "learner":
            if alive and self.learner_alive is False:
                self._learner_joined.set()
            self.learner_alive = alive
            if not alive:
                log.warning(
                    "actor %d: the learner is gone; pausing until it is back", self.actor_id
                )

    def _on_any_learner(self, key: str, alive: bool) -> None:
        try:
            run, role, _ = keys.parse_alive(key)
        except ValueError:
            return
        if role == "learner":
            with self._lock:
                (self._learner_runs.add if alive else self._learner_runs.discard)(run)

    def ahead(self, now: float | None = None) -> bool:
        """True while this actor has sent more than its share of what the learner used
        (plus one burst): the learner trains at a fixed update-to-data ratio, so anything
        beyond that would be dropped as surplus."""
        if self.learner_steps is None:
            return False
        if self._rebase:
            self._rebase = False
            self.base_steps, self.sent_steps = self.learner_steps, 0
        now = time.monotonic() if now is None else now
        if now - self._progress_t > self.starved_after():
            return False  # the learner took nothing for a while: never wait on each other
        n = max(1, len(self.actors_alive))
        share = (self.learner_steps - self.base_steps) / n
        return self.sent_steps > share + self.slack(n)

    def slack(self, n_actors: int) -> int:
        """Env steps an actor may run ahead of its share: one round's episodes split over
        the actors, plus one episode. More only queues episodes at the learner, and an
        episode that waits there is acted with older weights (policy lag)."""
        return self.limit * (-(-self.update_every // n_actors) + 1)

    def pull_initial_weights(self, deadline_s: float, mismatch_grace_s: float = 5.0) -> None:
        """Ask ``weights/latest`` until the learner answers (it may start after us).

        Raises ``C.ConfigError`` when the learner's weights do not fit our policy (another
        env/algo config), or when for ``mismatch_grace_s`` only learners of other runs are
        alive (another ``run.id``); ``TimeoutError`` after ``deadline_s`` without weights."""
        t0, wait = time.monotonic(), 0.2
        # every learner reachable from here, whatever its run: names the right run.id
        watch = self.transport.watch_liveliness(
            f"{keys.PREFIX}/*/alive/learner/*", self._on_any_learner
        )
        try:
            while not self.stop.is_set():
                data = self.transport.get(keys.weights_latest(self.run), timeout_s=2.0)
                if data is not None:
                    try:
                        if self._apply(data):
                            return
                    except ProtocolError as e:
                        if e.reason in (SPEC, BAD_SHAPE):
                            raise C.ConfigError(
                                f"actor {self.actor_id}: the learner's weights do not fit this "
                                f"actor's policy ({e}); start it with the learner's env and "
                                "algo config"
                            ) from None
                        log.warning("actor %d: rejected weights (%s)", self.actor_id, e)
                waited = time.monotonic() - t0
                with self._lock:
                    others = sorted(self._learner_runs - {self.run})
                if others and waited > mismatch_grace_s and self.run not in self._learner_runs:
                    raise C.ConfigError(
                        f"actor {self.actor_id}: run.id {self.run!r} has no learner at "
                        f"{self._where()}, but run.id {', '.join(map(repr, others))} has one "
                        "there: give the actor the learner's run.id"
                    )
                if waited > deadline_s:
                    raise TimeoutError(
                        f"actor {self.actor_id}: no weights from a learner of run.id "
                        f"{self.run!r} on {keys.weights_latest(self.run)} at {self._where()} "
                        f"after {deadline_s:g}s (transport.connect_deadline_s)"
                    )
                log.info(
                    "actor %d: waiting for the learner's weights (retry in %.1fs)",
                    self.actor_id,
                    wait,
                )
                self.stop.wait(wait)
                wait = min(2 * wait, 5.0)
        finally:
            watch.close()

    def _where(self) -> str:
        t = self.cfg.transport
        return t.connect or t.listen or "(no endpoint)"

    def serve(self) -> None:
        """Act until the learner says stop (or ``stop`` is set)."""
        try:
            self.start()
            while not self.stop.is_set():
                self.poll()
        finally:
            self.finish()

    def start(self) -> None:
        """Our liveliness token and subscriptions, then the learner's current weights
        (waiting for a learner up to ``transport.connect_deadline_s``)."""
        t = self.transport
        self._handles += [
            t.liveliness_token(keys.alive(self.run, "actor", self.actor_id)),
            t.subscribe(keys.weights(self.run), self._on_weights),
            t.subscribe(keys.control(self.run), self._on_control),
            t.subscribe(keys.status(self.run), self._on_control),
            t.watch_liveliness(keys.alive_all(self.run), self._on_alive),
        ]
        self.pull_initial_weights(self.cfg.transport.connect_deadline_s)
        self._started = not self.stop.is_set()
        # stats at once: they carry the version of the initial weights
        self._last_stats, self._t0 = float("-inf"), time.monotonic()
        self._steps0 = self.worker.env_steps

    def poll(self) -> None:
        """One pass: apply weights published since the last pass, then one step of every
        env (streaming the episodes it finishes), unless paused: the learner is gone, or
        flow control says we are ahead (then wait briefly for new weights)."""
        w = self.worker
        if self._learner_joined.is_set():
            self._learner_joined.clear()
            self._resync()
        with self._lock:
            data, self._latest = self._latest, None
        if data is not None:
            self._apply_published(data)
        if self.learner_alive is False or (self.flow_control and self.ahead()):
            # paused: until new weights arrive, or the next check of the learner's progress
            self._wake.wait(0.05)
            self._wake.clear()
        else:
            for rec in w.step():
                self.transport.put(self._key, episode_bytes(rec, self.run, self.sender), block=True)
                self.sent_steps += rec.env_steps
                self._returns = (self._returns + [rec.episode_return])[-20:]
        if time.monotonic() - self._last_stats >= 2.0:
            self._put_stats()
            self._last_stats = time.monotonic()

    def finish(self) -> None:
        """A last stats report (what this actor ended with), then close what we opened."""
        try:
            if self._started:
                try:
                    self._put_stats()
                except Exception as e:
                    log.debug("final stats put failed: %s", e)
        finally:
            self._started = False
            for h in self._handles:
                h.close()
            self._handles = []

    def _put_stats(self) -> None:
        w = self.worker
        rate = (w.env_steps - self._steps0) / max(time.monotonic() - self._t0, 1e-9)
        r = self._returns
        msg = Stats(
            run=self.run,
            sender=self.sender,
            env_steps_per_s=float(rate),
            episodes=w.episodes,
            weights_version=w.weights_version,
            mean_return=float(sum(r) / len(r)) if r else 0.0,
            queue_len=0,
        )
        self.transport.put(keys.stats(self.run, self.actor_id), encode(msg), block=False)


def run_actor(
    cfg: C.Config,
    actor_id: int,
    incarnation: int | None = None,
    stop: threading.Event | None = None,
) -> None:
    """Serve one actor until ``stop`` is set (the launcher sets it on SIGTERM/SIGINT)."""
    torch.set_num_threads(1)
    stop = stop if stop is not None else threading.Event()
    if incarnation is None:
        # a restarted container gets a later incarnation: its sequence numbers start anew
        incarnation = int(time.time() * 1000) % (2**31) + os.getpid() % 1000
    with actor_transport(cfg) as transport:
        ActorService(cfg, actor_id, incarnation, transport, stop=stop).serve()
