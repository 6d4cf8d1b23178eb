"""1,000 hostile inputs through the learner's ingest path: each one raises ProtocolError
with the reason its kind of damage calls for, and nothing ever raises anything else."""

from __future__ import annotations

import copy
from collections import Counter

import msgpack
import numpy as np
import pytest

from protocol import errors
from protocol.codec import decode, encode
from protocol.errors import ProtocolError
from protocol.messages import SCHEMA_VERSION, Episode, Message, Weights, make_weights
from protocol.testing import random_episode
from protocol.validate import SequenceTracker, validate_episode, validate_weights
from tests.protocol.golden_messages import golden_messages
from tests.protocol.helpers import SPEC

RUN = "test"
MAX_BYTES = 256 * 1024
N_CASES = 1000


def ingest(data: bytes, tracker: SequenceTracker) -> Message:
    """What the learner does with every payload before it touches a buffer."""
    msg = decode(data, max_bytes=MAX_BYTES, run=RUN)
    if isinstance(msg, Episode):
        validate_episode(msg, SPEC, RUN)
        tracker.accept_episode(msg)
    elif isinstance(msg, Weights):
        validate_weights(msg)
    return msg


def _raw(msg: Message) -> dict:
    return msgpack.unpackb(encode(msg), raw=False)


def _pack(obj: dict) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _oracle_random(data: bytes) -> str | None:
    """The reason random bytes must get (None: they happen to be a plausible message)."""
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except Exception:
        return errors.NOT_MSGPACK
    if not isinstance(obj, dict):
        return errors.BAD_TYPE
    if "schema" not in obj:
        return errors.MISSING_FIELD
    return None


def _episode(rng) -> Episode:
    return random_episode(
        SPEC,
        int(rng.integers(1, SPEC.max_steps + 1)),
        rng=rng,
        run=RUN,
        seq=int(rng.integers(0, 100)),
    )


def _weights(rng) -> Weights:
    return make_weights(
        run=RUN,
        sender="learner",
        version=1,
        learner_step=2,
        env_steps=3,
        tensors={"w": rng.standard_normal((3, 4)).astype(np.float32), "b": np.zeros(4, np.float32)},
    )


def _valid(rng) -> Message:
    choice = int(rng.integers(0, 3))
    if choice == 0:
        return _episode(rng)
    if choice == 1:
        return _weights(rng)
    msg = copy.copy(golden_messages()[str(rng.choice(["hello", "status", "stats", "control"]))])
    msg.run = RUN
    return msg


# Each maker returns (payload, expected reason); the reason None means "a ProtocolError of
# any reason, or a message that passes every check" (a bit flip can land in a value).


def random_bytes(rng):
    data = rng.bytes(int(rng.integers(0, 300)))
    return data, _oracle_random(data)


def random_bytes_bad_marker(rng):
    return b"\xc1" + rng.bytes(int(rng.integers(0, 64))), errors.NOT_MSGPACK  # 0xc1: never used


def truncated(rng):
    data = encode(_valid(rng))
    return data[: int(rng.integers(0, len(data)))], errors.NOT_MSGPACK


def trailing_garbage(rng):
    return encode(_valid(rng)) + rng.bytes(int(rng.integers(1, 8))), errors.NOT_MSGPACK


def bit_flip(rng):
    data = bytearray(encode(_valid(rng)))
    for _ in range(int(rng.integers(1, 4))):
        i = int(rng.integers(0, len(data)))
        data[i] ^= 1 << int(rng.integers(0, 8))
    return bytes(data), None


def wrong_schema(rng):
    obj = _raw(_valid(rng))
    v = SCHEMA_VERSION  # the versions either side of ours, and values of the wrong type
    obj["schema"] = [0, v - 1, v + 1, 99, -1, str(v), float(v), None][int(rng.integers(0, 8))]
    return _pack(obj), errors.SCHEMA


def unknown_field(rng):
    obj = _raw(_valid(rng))
    obj["extra_" + str(int(rng.integers(0, 1000)))] = 1
    return _pack(obj), errors.SCHEMA


def wrong_kind(rng):
    obj = _raw(_valid(rng))
    obj["kind"] = ["bogus", "", "Episode", 7, None, b"episode"][int(rng.integers(0, 6))]
    return _pack(obj), errors.KIND


def missing_field(rng):
    obj = _raw(_valid(rng))
    del obj[str(rng.choice(sorted(obj)))]
    return _pack(obj), errors.MISSING_FIELD


def wrong_field_type(rng):
    obj = _raw(_valid(rng))
    name = str(rng.choice(sorted(set(obj) - {"schema", "kind"})))
    value = obj[name]
    bad = "text" if not isinstance(value, str) else 12
    if isinstance(value, dict):  # an array or tensors map
        bad = [1, 2, 3]
    obj[name] = bad
    reason = errors.BAD_ARRAY if isinstance(value, dict) and "dtype" in value else errors.BAD_TYPE
    return _pack(obj), reason


def bad_enum(rng):
    msg = copy.copy(golden_messages()[str(rng.choice(["status", "control"]))])
    msg.run = RUN
    obj = _raw(msg)
    obj["state" if "state" in obj else "command"] = "explode"
    return _pack(obj), errors.BAD_TYPE


def wrong_shape(rng):
    ep = _episode(rng)
    name = str(rng.choice(Episode.ARRAYS))
    a = getattr(ep, name)
    setattr(ep, name, np.concatenate([a, a[:1]]) if rng.integers(0, 2) else a[..., None])
    return encode(ep), errors.BAD_SHAPE


def shape_data_mismatch(rng):
    obj = _raw(_episode(rng))
    arr = obj[str(rng.choice(Episode.ARRAYS))]
    arr["shape"] = [d + 1 for d in arr["shape"]]
    return _pack(obj), errors.BAD_ARRAY


def malformed_shape(rng):
    obj = _raw(_episode(rng))
    arr = obj[str(rng.choice(Episode.ARRAYS))]
    arr["shape"] = [[-1], [2**40], "3", [1.5], [1] * 9, None][int(rng.integers(0, 6))]
    return _pack(obj), errors.BAD_SHAPE


def wrong_dtype(rng):
    ep = _episode(rng)
    name = str(rng.choice(Episode.ARRAYS))
    a = getattr(ep, name)
    setattr(ep, name, a.astype(np.float64 if a.dtype != np.float64 else np.float32))
    return encode(ep), errors.BAD_DTYPE


def forbidden_dtype(rng):
    if rng.integers(0, 2):
        obj = _raw(_episode(rng))
        arrays = [obj[str(rng.choice(Episode.ARRAYS))]]
    else:
        obj = _raw(_weights(rng))
        arrays = list(obj["tensors"].values())
    arrays[0]["dtype"] = ["object", "complex64", ">f4", "<f4", "O", "float128", 3][
        int(rng.integers(0, 7))
    ]
    return _pack(obj), errors.BAD_DTYPE


def non_finite(rng):
    ep = _episode(rng)
    name = str(rng.choice(["rewards", "graph_logp", "state"]))  # state is float32 in SPEC
    a = getattr(ep, name)
    a.reshape(-1)[int(rng.integers(0, a.size))] = [np.nan, np.inf, -np.inf][int(rng.integers(0, 3))]
    return encode(ep), errors.NON_FINITE


def non_finite_scalar(rng):
    obj = _raw(_episode(rng))
    obj["episode_return"] = float(rng.choice([np.nan, np.inf, -np.inf]))
    return _pack(obj), errors.NON_FINITE


def oversized(rng):
    return b"\x00" * (MAX_BYTES + 1 + int(rng.integers(0, 1000))), errors.TOO_LARGE


def hostile_length_prefix(rng):
    # a bin32 header announcing 4 GiB, then a few bytes: must fail without allocating it
    return b"\x81\xa4data\xc6\xff\xff\xff\xff" + rng.bytes(16), errors.NOT_MSGPACK


def wrong_run(rng):
    msg = _valid(rng)
    msg.run = str(rng.choice(["other", "", "test2", "TEST"]))
    return encode(msg), errors.RUN_ID


def replayed_seq(rng):
    return encode(_episode(rng)), errors.SEQUENCE  # fed twice: see the test


def bad_actions(rng):
    ep = _episode(rng)
    t, i = int(rng.integers(0, ep.env_steps)), int(rng.integers(0, SPEC.n_agents))
    if rng.integers(0, 2):
        ep.actions[t, i] = [SPEC.n_actions, -1, 300][int(rng.integers(0, 3))]
    else:
        ep.avail[t, i, ep.actions[t, i]] = 0  # the taken action was not available
    return encode(ep), errors.SPEC


def bad_graph(rng):
    ep = _episode(rng)
    ep.adjacency[int(rng.integers(0, ep.env_steps + 1)), :, int(rng.integers(0, 3))] = False
    return encode(ep), errors.SPEC


def too_long(rng):
    ep = random_episode(SPEC, SPEC.max_steps + 1, rng=rng, run=RUN)
    return encode(ep), errors.SPEC


def weights_tampered(rng):
    obj = _raw(_weights(rng))
    t = obj["tensors"]["w"]
    data = bytearray(t["data"])
    data[int(rng.integers(0, len(data)))] ^= 0x10
    t["data"] = bytes(data)
    return _pack(obj), errors.BAD_ARRAY


MAKERS = [
    random_bytes,
    random_bytes_bad_marker,
    truncated,
    trailing_garbage,
    bit_flip,
    wrong_schema,
    unknown_field,
    wrong_kind,
    missing_field,
    wrong_field_type,
    bad_enum,
    wrong_shape,
    shape_data_mismatch,
    malformed_shape,
    wrong_dtype,
    forbidden_dtype,
    non_finite,
    non_finite_scalar,
    oversized,
    hostile_length_prefix,
    wrong_run,
    replayed_seq,
    bad_actions,
    bad_graph,
    too_long,
    weights_tampered,
]


def test_valid_inputs_pass_the_ingest_path():
    rng = np.random.default_rng(1)
    for _ in range(50):
        msg = _valid(rng)
        assert ingest(encode(msg), SequenceTracker()) == msg


def test_fuzz_1000_hostile_inputs():
    rng = np.random.default_rng(20240613)
    seen: Counter = Counter()
    for case in range(N_CASES):
        maker = MAKERS[case % len(MAKERS)]
        data, want = maker(rng)
        tracker = SequenceTracker()
        if maker is replayed_seq:
            ingest(data, tracker)  # the first delivery is fine, the replay is not
        try:
            ingest(data, tracker)
        except ProtocolError as e:
            assert e.reason in errors.REASONS
            if want is not None:
                assert e.reason == want, f"case {case} ({maker.__name__}): {e}"
            seen[e.reason] += 1
        except Exception as e:  # anything but ProtocolError is a bug
            pytest.fail(f"case {case} ({maker.__name__}) raised {type(e).__name__}: {e}")
        else:
            assert want is None, f"case {case} ({maker.__name__}) was accepted"
            seen["accepted"] += 1
    # every reason the learner can count shows up
    assert set(errors.REASONS) <= set(seen), sorted(set(errors.REASONS) - set(seen))


@pytest.mark.parametrize("payload", [None, "text", 12, [b"x"], bytearray(b"\x90")])
def test_decode_non_bytes_or_wrong_top_level(payload):
    with pytest.raises(ProtocolError) as e:
        decode(payload)
    assert e.value.reason == errors.BAD_TYPE


def test_deeply_nested_input_is_not_msgpack_or_bad_type():
    data = b"\x91" * 100_000 + b"\x00"  # [[[[...]]]]: msgpack's own nesting limit
    with pytest.raises(ProtocolError) as e:
        decode(data)
    assert e.value.reason in (errors.NOT_MSGPACK, errors.BAD_TYPE)


def test_bool_padding_bits_must_be_zero():
    obj = _raw(random_episode(SPEC, 2, run=RUN))
    adj = obj["adjacency"]
    assert int(np.prod(adj["shape"])) % 8 == 4  # 3 * 4 * 3 bits: 4 padding bits
    adj["data"] = adj["data"][:-1] + bytes([adj["data"][-1] | 1])
    with pytest.raises(ProtocolError) as e:
        decode(_pack(obj))
    assert e.value.reason == errors.BAD_ARRAY
