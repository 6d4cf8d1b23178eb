"""The one exception the protocol raises for bad input, and its fixed set of reasons.

The reasons double as the ``reason`` label of ``ddfg_messages_rejected_total``, so the set is
small and fixed; ``detail`` carries the human-readable specifics (never used as a label).
"""

from __future__ import annotations

TOO_LARGE = "too_large"  # payload over the size cap (checked before unpacking)
NOT_MSGPACK = "not_msgpack"  # not one well-formed msgpack object
SCHEMA = "schema"  # unknown protocol version, or a field that version does not define
KIND = "kind"  # unknown message kind, or not the kind the receiver expects
MISSING_FIELD = "missing_field"  # a required field is absent
BAD_TYPE = "bad_type"  # a field of the wrong type, or a value outside its enumeration
BAD_ARRAY = "bad_array"  # an array map that is malformed, or whose bytes don't match
BAD_DTYPE = "bad_dtype"  # a dtype outside the whitelist or not the one expected
BAD_SHAPE = "bad_shape"  # a malformed shape, or not the one the spec implies
NON_FINITE = "non_finite"  # NaN or infinity where numbers must be finite
RUN_ID = "run_id"  # a message of another run
SEQUENCE = "sequence"  # a replayed or stale (actor, incarnation, seq)
SPEC = "spec"  # values inconsistent with the env spec (length, action range, masks, graph)

REASONS = frozenset(
    {
        TOO_LARGE,
        NOT_MSGPACK,
        SCHEMA,
        KIND,
        MISSING_FIELD,
        BAD_TYPE,
        BAD_ARRAY,
        BAD_DTYPE,
        BAD_SHAPE,
        NON_FINITE,
        RUN_ID,
        SEQUENCE,
        SPEC,
    }
)


class ProtocolError(ValueError):
    """A message that must be dropped. ``reason`` is one of ``REASONS``."""

    def __init__(self, reason: str, detail: str = ""):
        if reason not in REASONS:
            raise ValueError(f"unknown ProtocolError reason {reason!r}")
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}" if detail else reason)
