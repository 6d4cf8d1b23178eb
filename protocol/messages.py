"""The messages of the wire protocol (schema 3), as plain dataclasses.

Every message carries ``schema`` (protocol version), ``kind`` (a class constant), ``run``
(the run id) and ``sender`` (``"actor/3"``, ``"learner"``). Fields are keyword-only.
Each field's wire type is in its metadata (``wire``: int, float, str, bool, array, arrays,
floats;
``choices`` for enumerations); ``protocol.codec`` reads it, so adding a field here changes
the format and needs a ``SCHEMA_VERSION`` bump (the golden-bytes test enforces this).

Shapes: T steps, N agents, A actions, M factors, O obs dim, S state dim.
"""

from __future__ import annotations

import dataclasses
import hashlib
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from protocol.schema import ARRAY_NAMES, EPISODE_FIELDS, describe, python_type

SCHEMA_VERSION = 3  # 3: Weights.schedule_state, a generic map, for 2's one schedule field

# dtype names allowed on the wire (data always little-endian)
DTYPES = ("bool", "uint8", "int8", "int16", "int32", "int64", "float16", "float32", "float64")


def _f(wire: str, *, choices: tuple[str, ...] | None = None, **kw: Any) -> Any:
    return field(metadata={"wire": wire, "choices": choices}, **kw)


def _values_equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)):
            return False
        if a.dtype != b.dtype or a.shape != b.shape:
            return False
        return bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return a.keys() == b.keys() and all(_values_equal(a[k], b[k]) for k in a)
    return type(a) is type(b) and a == b


@dataclass(kw_only=True, eq=False)
class Message:
    """Fields common to every message."""

    KIND: ClassVar[str] = ""

    run: str = _f("str")
    sender: str = _f("str")
    schema: int = _f("int", default=SCHEMA_VERSION)

    @property
    def kind(self) -> str:
        return self.KIND

    def __eq__(self, other: object) -> bool:
        # arrays compare by dtype, shape and values (NaN == NaN), not element-wise
        if type(other) is not type(self):
            return NotImplemented
        return all(
            _values_equal(getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self)
        )

    __hash__ = None  # mutable, holds arrays


def _episode_from_record(cls, rec: Any, *, run: str, sender: str) -> Episode:
    """From any object with the episode fields (``protocol.schema.EpisodeRecord``)."""
    return cls(run=run, sender=sender, **{f.name: getattr(rec, f.name) for f in EPISODE_FIELDS})


# One finished episode of T >= 1 steps from one env of one actor: the header plus the
# fields of ``protocol.schema.EPISODE_FIELDS``, in their order (the wire's too).
Episode = dataclasses.make_dataclass(
    "Episode",
    [(f.name, python_type(f), _f(f.wire)) for f in EPISODE_FIELDS],
    bases=(Message,),
    kw_only=True,
    eq=False,
    namespace={
        "__module__": __name__,
        "__doc__": "One finished episode of T >= 1 steps from one env of one actor.\n" + describe(),
        "KIND": "episode",
        "ARRAYS": ARRAY_NAMES,
        "T": property(lambda self: self.env_steps),
        "from_record": classmethod(_episode_from_record),
    },
)


@dataclass(kw_only=True, eq=False)
class Weights(Message):
    """A published set of network weights. ``hash`` = ``weights_hash(tensors)``;
    ``env_steps`` is the learner's global count (actors anneal epsilon by it);
    ``schedule_state``: the run's schedule state, name -> finite float, as the learner's
    ``ddfg.schedule`` publishes it (opaque here): actors evaluate their schedules from it
    and their own count of env steps."""

    KIND: ClassVar[str] = "weights"

    version: int = _f("int")
    learner_step: int = _f("int")
    env_steps: int = _f("int")
    hash: str = _f("str")
    tensors: dict[str, np.ndarray] = _f("arrays")
    schedule_state: dict[str, float] = _f("floats", default_factory=dict)


@dataclass(kw_only=True, eq=False)
class Hello(Message):
    """A process announces itself (``role`` "actor"/"learner"/..., ``id`` within the role)."""

    KIND: ClassVar[str] = "hello"

    role: str = _f("str")
    id: int = _f("int")
    incarnation: int = _f("int")
    pid: int = _f("int")
    host: str = _f("str", default="")


@dataclass(kw_only=True, eq=False)
class Status(Message):
    """Learner -> actors: the global env-step count, the latest weights version, the state."""

    KIND: ClassVar[str] = "status"
    # stopping: the run is over (actors stop); interrupted: this learner process is going
    # away before the end (a restart: actors pause until a learner is back)
    STATES: ClassVar[tuple[str, ...]] = ("running", "stopping", "interrupted")

    env_steps: int = _f("int")
    version: int = _f("int")
    state: str = _f("str", choices=STATES)


@dataclass(kw_only=True, eq=False)
class Stats(Message):
    """Actor statistics (floats must be finite: send 0.0 before the first episode)."""

    KIND: ClassVar[str] = "stats"

    env_steps_per_s: float = _f("float")
    episodes: int = _f("int")
    mean_return: float = _f("float")
    weights_version: int = _f("int")
    queue_len: int = _f("int")


@dataclass(kw_only=True, eq=False)
class Control(Message):
    """A command to every process of the run."""

    KIND: ClassVar[str] = "control"
    COMMANDS: ClassVar[tuple[str, ...]] = ("stop", "pause", "resume")

    command: str = _f("str", choices=COMMANDS)


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.KIND: cls for cls in (Episode, Weights, Hello, Status, Stats, Control)
}


def canonical_array(a: Any) -> np.ndarray:
    """C-contiguous little-endian copy-if-needed of ``a`` (the form hashed and sent)."""
    arr = np.asarray(a)
    if arr.dtype.byteorder == ">":
        arr = arr.astype(arr.dtype.newbyteorder("<"))
    # not np.ascontiguousarray: it turns 0-d arrays into 1-d ones
    return arr if arr.flags.c_contiguous else arr.copy(order="C")


def weights_hash(tensors: Mapping[str, Any]) -> str:
    """sha256 hex over the canonical bytes of the tensors, by sorted name.

    Per tensor: name, dtype name, shape and raw little-endian C-order bytes, each
    length-prefixed so no two different dicts hash the same byte stream (bool: 1 byte/elem).
    """
    h = hashlib.sha256()
    for name in sorted(tensors):
        arr = canonical_array(tensors[name])
        nb, dt = name.encode(), arr.dtype.name.encode()
        h.update(struct.pack("<I", len(nb)) + nb + struct.pack("<I", len(dt)) + dt)
        h.update(struct.pack("<I", arr.ndim) + struct.pack(f"<{arr.ndim}Q", *arr.shape))
        h.update(struct.pack("<Q", arr.nbytes))
        h.update(arr.tobytes())
    return h.hexdigest()


def make_weights(
    *,
    run: str,
    sender: str,
    version: int,
    learner_step: int,
    env_steps: int,
    tensors: Mapping[str, Any],
    schedule_state: Mapping[str, float] | None = None,
) -> Weights:
    """Weights with the hash filled in. ``tensors``: name -> array-like (CPU torch tensors
    work: they convert through ``np.asarray``; call ``.detach()`` first)."""
    arrays = {str(k): canonical_array(v) for k, v in tensors.items()}
    return Weights(
        run=run,
        sender=sender,
        version=int(version),
        learner_step=int(learner_step),
        env_steps=int(env_steps),
        hash=weights_hash(arrays),
        tensors=arrays,
        schedule_state={str(k): float(v) for k, v in (schedule_state or {}).items()},
    )
