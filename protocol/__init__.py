"""The wire protocol: the episode schema, messages, codec, key expressions, validation,
transports.

The only package that knows msgpack (``codec``) and Zenoh (``transport``, imported lazily:
``import protocol`` never loads Zenoh).
"""

from protocol import keys, schema
from protocol.codec import DEFAULT_MAX_BYTES, decode, encode
from protocol.errors import REASONS, ProtocolError
from protocol.messages import (
    SCHEMA_VERSION,
    Control,
    Episode,
    Hello,
    Message,
    Stats,
    Status,
    Weights,
    make_weights,
    weights_hash,
)
from protocol.transport import (
    Handle,
    InProcessHub,
    InProcessTransport,
    Transport,
    TransportError,
    ZenohTransport,
    make_transport,
)
from protocol.validate import EpisodeSpec, SequenceTracker, validate_episode, validate_weights

__all__ = [
    "DEFAULT_MAX_BYTES",
    "REASONS",
    "SCHEMA_VERSION",
    "Control",
    "Episode",
    "EpisodeSpec",
    "Handle",
    "Hello",
    "InProcessHub",
    "InProcessTransport",
    "Message",
    "ProtocolError",
    "SequenceTracker",
    "Stats",
    "Status",
    "Transport",
    "TransportError",
    "Weights",
    "ZenohTransport",
    "decode",
    "encode",
    "keys",
    "schema",
    "make_transport",
    "make_weights",
    "validate_episode",
    "validate_weights",
    "weights_hash",
]
