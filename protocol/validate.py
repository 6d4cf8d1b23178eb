"""Semantic checks of decoded messages against the env spec and the run.

``protocol.codec.decode`` guarantees well-typed fields; these checks guarantee that an
episode fits the replay buffer's shapes and dtypes, holds finite numbers, legal actions and
well-formed factor graphs, belongs to this run and is not a replay. Every failure is a
``ProtocolError`` whose ``reason`` the learner counts.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from protocol.errors import (
    BAD_ARRAY,
    BAD_DTYPE,
    BAD_SHAPE,
    BAD_TYPE,
    KIND,
    NON_FINITE,
    RUN_ID,
    SCHEMA,
    SEQUENCE,
    SPEC,
    ProtocolError,
)
from protocol.messages import SCHEMA_VERSION, Episode, Message, Weights, weights_hash
from protocol.schema import ARRAYS, EPISODE_FIELDS, OBS_DTYPES, EpisodeSpec

__all__ = ["OBS_DTYPES", "EpisodeSpec", "SequenceTracker", "validate_episode", "validate_weights"]


def _check_header(msg: Message, cls: type, run_id: str | None) -> None:
    if not isinstance(msg, cls):
        raise ProtocolError(KIND, f"expected {cls.__name__}, got {type(msg).__name__}")
    if msg.schema != SCHEMA_VERSION:
        raise ProtocolError(SCHEMA, f"schema {msg.schema!r}")
    if run_id is not None and msg.run != run_id:
        raise ProtocolError(RUN_ID, f"run {msg.run!r}, expected {run_id!r}")


def _is_int(v: Any) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool)


def validate_episode(ep: Episode, spec: EpisodeSpec, run_id: str | None) -> None:
    """Raise ProtocolError unless ``ep`` is a well-formed episode of ``run_id`` for ``spec``.

    Checks, in order: kind, schema, run id; non-negative ids and 1 <= T <= max_steps (spec);
    every array's type, dtype and shape for T = env_steps; finite obs/state (when float),
    rewards, graph_logp and return (non_finite); masks in {0, 1}, actions in [0, A) and
    available at their step, every factor column with >= 1 agent at every step (spec).
    ``run_id=None`` skips the run check (a caller that already checked it in ``decode``).
    """
    _check_header(ep, Episode, run_id)
    for name in (f.name for f in EPISODE_FIELDS if f.wire == "int"):
        v = getattr(ep, name)
        if not _is_int(v):
            raise ProtocolError(BAD_TYPE, f"{name} is {type(v).__name__}")
        if name != "seed" and v < 0:
            raise ProtocolError(SPEC, f"{name} = {v} < 0")
    T = int(ep.env_steps)
    if not 1 <= T <= spec.max_steps:
        raise ProtocolError(SPEC, f"T = {T} outside 1..{spec.max_steps}")
    for name, (shape, dtype) in spec.shapes(T).items():
        a = getattr(ep, name)
        if not isinstance(a, np.ndarray):
            raise ProtocolError(BAD_TYPE, f"{name} is {type(a).__name__}, not an array")
        if a.dtype.name != dtype:
            raise ProtocolError(BAD_DTYPE, f"{name}: {a.dtype}, expected {dtype}")
        if a.shape != shape:
            raise ProtocolError(BAD_SHAPE, f"{name}: {a.shape}, expected {shape}")
    if not isinstance(ep.terminated, bool | np.bool_):
        raise ProtocolError(BAD_TYPE, "terminated is not a bool")
    if not isinstance(ep.episode_return, int | float | np.number) or isinstance(
        ep.episode_return, bool
    ):
        raise ProtocolError(BAD_TYPE, "episode_return is not a number")
    if not math.isfinite(ep.episode_return):
        raise ProtocolError(NON_FINITE, "episode_return")
    for f in ARRAYS:
        a = getattr(ep, f.name)
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            raise ProtocolError(NON_FINITE, f.name)
        if f.binary and a.max(initial=0) > 1:
            raise ProtocolError(SPEC, f"{f.name} holds values other than 0/1")
    acts = ep.actions
    if acts.min(initial=0) < 0 or acts.max(initial=0) >= spec.n_actions:
        raise ProtocolError(SPEC, f"actions outside [0, {spec.n_actions})")
    taken = np.take_along_axis(ep.avail[:T], acts.astype(np.intp)[..., None], axis=2)
    if not taken.all():
        t, i = np.argwhere(taken[..., 0] == 0)[0]
        raise ProtocolError(SPEC, f"unavailable action {acts[t, i]} of agent {i} at step {t}")
    if spec.n_factors and not ep.adjacency.any(axis=1).all():
        raise ProtocolError(SPEC, "a factor with no agents")


class SequenceTracker:
    """Rejects replayed or stale episodes: per actor, the latest incarnation and its last seq.

    A higher incarnation (a restarted actor) resets the count; a lower one is stale.
    Thread-safe. ``accept`` returns how many seqs were skipped (lost episodes), usually 0.
    """

    def __init__(self) -> None:
        self._last: dict[int, tuple[int, int]] = {}
        self._lock = threading.Lock()

    def accept(self, actor_id: int, incarnation: int, seq: int) -> int:
        with self._lock:
            prev = self._last.get(actor_id)
            gap = 0
            if prev is not None:
                inc, last = prev
                if incarnation < inc:
                    raise ProtocolError(
                        SEQUENCE, f"actor {actor_id}: stale incarnation {incarnation} < {inc}"
                    )
                if incarnation == inc:
                    if seq <= last:
                        raise ProtocolError(SEQUENCE, f"actor {actor_id}: seq {seq} <= {last}")
                    gap = seq - last - 1
            self._last[actor_id] = (incarnation, seq)
            return gap

    def accept_episode(self, ep: Episode) -> int:
        return self.accept(int(ep.actor_id), int(ep.incarnation), int(ep.seq))

    def forget(self, actor_id: int) -> None:
        with self._lock:
            self._last.pop(actor_id, None)


def validate_weights(
    w: Weights,
    expected_names_shapes: Mapping[str, Sequence[int]] | None = None,
    *,
    run_id: str | None = None,
) -> None:
    """Raise ProtocolError unless ``w`` is intact: names and shapes as expected (spec /
    bad_shape, when given), finite float tensors (non_finite), hash matching (bad_array)."""
    _check_header(w, Weights, run_id)
    for name in ("version", "learner_step", "env_steps"):
        v = getattr(w, name)
        if not _is_int(v):
            raise ProtocolError(BAD_TYPE, f"{name} is {type(v).__name__}")
        if v < 0:
            raise ProtocolError(SPEC, f"{name} = {v} < 0")
    state = w.schedule_state
    if not isinstance(state, Mapping) or not all(
        isinstance(k, str) and isinstance(v, float) for k, v in state.items()
    ):
        raise ProtocolError(BAD_TYPE, "schedule_state must be a dict of str -> float")
    bad = sorted(k for k, v in state.items() if not math.isfinite(v))
    if bad:
        raise ProtocolError(NON_FINITE, f"schedule_state {bad}")
    if not isinstance(w.tensors, Mapping) or not all(
        isinstance(t, np.ndarray) for t in w.tensors.values()
    ):
        raise ProtocolError(BAD_TYPE, "tensors must be a dict of arrays")
    if expected_names_shapes is not None:
        want, got = set(expected_names_shapes), set(w.tensors)
        if want != got:
            raise ProtocolError(
                SPEC, f"missing {sorted(want - got)}, unexpected {sorted(got - want)}"
            )
        for name, shape in expected_names_shapes.items():
            if w.tensors[name].shape != tuple(shape):
                raise ProtocolError(
                    BAD_SHAPE, f"{name}: {w.tensors[name].shape}, expected {tuple(shape)}"
                )
    for name, t in w.tensors.items():
        if t.dtype.kind == "f" and not np.isfinite(t).all():
            raise ProtocolError(NON_FINITE, name)
    if not isinstance(w.hash, str) or weights_hash(w.tensors) != w.hash:
        raise ProtocolError(BAD_ARRAY, "hash does not match the tensors")
