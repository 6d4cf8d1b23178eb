"""Bytes in, validated episodes into the learner; everything else is dropped and counted.

Every transport (local, Zenoh) hands raw payloads to ``Ingest.accept``: decode (schema, kind,
run id, size cap), validate against the env and algorithm spec (shapes, dtypes, finite
values, available actions), per-actor sequence numbers, then ``Learner.insert``. A rejected
message never reaches a buffer; it is counted under its reason and logged at most once per
reason per minute.
"""

from __future__ import annotations

import collections
import logging
import threading
import time

import numpy as np

from protocol import (
    DEFAULT_MAX_BYTES,
    Episode,
    EpisodeSpec,
    ProtocolError,
    SequenceTracker,
    decode,
    validate_episode,
)

log = logging.getLogger("ddfg.learner")

SURPLUS = "surplus"  # more episodes than the update ratio can use: dropped, not buffered
QUEUE_FULL = "queue_full"


def episode_max_bytes(spec: EpisodeSpec) -> int:
    """A generous size cap for an encoded episode of ``spec``: twice its arrays at the longest
    length plus 64 KiB of fields. (With the codec's 64 MiB default, a flood of oversized
    payloads could fill the bounded ingest queue with gigabytes before being rejected.)"""
    arrays = 0
    for shape, dtype in spec.shapes(spec.max_steps).values():
        n = int(np.prod(shape))
        arrays += (n + 7) // 8 if dtype == "bool" else n * np.dtype(dtype).itemsize
    return min(DEFAULT_MAX_BYTES, 2 * arrays + 65536)


class Ingest:
    def __init__(
        self,
        learner,
        run_id: str,
        *,
        metrics=None,
        max_bytes: int | None = None,
        max_pending: int | None = None,
    ):
        """``max_bytes``: the payload size cap (default: ``episode_max_bytes`` of the spec)."""
        self.learner, self.run_id, self.metrics = learner, run_id, metrics
        self.spec = EpisodeSpec.of(learner.spec, learner.algo.n_factors)
        self.max_bytes = max_bytes if max_bytes is not None else episode_max_bytes(self.spec)
        self.max_pending = max_pending
        self.tracker = SequenceTracker()
        self.rejected: collections.Counter[str] = collections.Counter()
        self.accepted = 0
        self.by_actor: collections.Counter[int] = collections.Counter()  # accepted, per actor
        # per actor: [weights version of its last episode, how many times that version changed
        # + 1]; bounded, unlike a set of versions, and shows an actor stuck on old weights
        self.versions_by_actor: dict[int, list[int]] = {}
        self.lost = 0  # sequence gaps: episodes an actor sent that never arrived
        self.recent_lags: collections.deque[int] = collections.deque(maxlen=64)  # progress
        self._last_log: dict[str, float] = {}
        # transport threads reject too (queue full, oversized): counts must not race
        self._lock = threading.Lock()

    def accept(self, data: bytes) -> Episode | None:
        """Insert the episode in ``data``; None if it was rejected."""
        try:
            ep = decode(data, max_bytes=self.max_bytes, run=self.run_id, expect=Episode)
            validate_episode(ep, self.spec, self.run_id)
            self.lost += self.tracker.accept_episode(ep)
        except ProtocolError as e:
            self.reject(e.reason, str(e))
            return None
        if self.max_pending is not None and self.learner.pending >= self.max_pending:
            # the learner is behind the update-to-data ratio: keep memory bounded
            self.reject(SURPLUS, f"{self.learner.pending} episodes wait for updates")
            return None
        lag = self.learner.version - int(ep.weights_version)
        self.learner.insert(ep)
        self.accepted += 1
        self.recent_lags.append(max(0, lag))
        self.by_actor[int(ep.actor_id)] += 1
        seen = self.versions_by_actor.setdefault(int(ep.actor_id), [int(ep.weights_version), 1])
        if seen[0] != int(ep.weights_version):
            seen[0] = int(ep.weights_version)
            seen[1] += 1
        if self.metrics is not None:
            self.metrics.env_steps.inc(ep.T)
            self.metrics.episodes.inc()
            self.metrics.policy_lag.observe(max(0, lag))
        return ep

    def reject(self, reason: str, detail: str = "") -> None:
        """Count a dropped message (thread-safe); log it at most once per reason per minute."""
        now = time.monotonic()
        with self._lock:
            self.rejected[reason] += 1
            n = self.rejected[reason]
            first = now - self._last_log.get(reason, -1e9) >= 60.0
            if first:
                self._last_log[reason] = now
        if self.metrics is not None:
            self.metrics.rejected.labels(reason=reason).inc()
        if first:
            log.warning("dropped a message (%s): %s [%d so far]", reason, detail, n)
