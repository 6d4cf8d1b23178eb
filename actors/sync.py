"""The actor's side of the wire: episodes out as bytes, weights in from bytes."""

from __future__ import annotations

from protocol import DEFAULT_MAX_BYTES, Episode, Weights, decode, encode, validate_weights


def episode_bytes(rec, run_id: str, sender: str) -> bytes:
    """An ``EpisodeRecord`` as an encoded ``Episode`` message."""
    return encode(Episode.from_record(rec, run=run_id, sender=sender))


def decode_weights(data: bytes, run_id: str, expected: dict | None = None) -> Weights:
    """Decode and check (hash, names, shapes) published weights; raises ProtocolError."""
    w = decode(data, max_bytes=DEFAULT_MAX_BYTES, run=run_id, expect=Weights)
    validate_weights(w, expected, run_id=run_id)
    return w


def apply_weights(worker, w: Weights) -> None:
    worker.set_weights(w.tensors, w.version, w.env_steps, schedule_state=w.schedule_state)


def expected_shapes(policy) -> dict:
    return {k: tuple(v.shape) for k, v in policy.state_dict().items()}
