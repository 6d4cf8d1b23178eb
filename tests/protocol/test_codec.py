"""Encoding round trips (hypothesis), determinism and the golden bytes of schema 3."""

from __future__ import annotations

import dataclasses

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from protocol import errors
from protocol.codec import decode, encode
from protocol.errors import ProtocolError
from protocol.messages import (
    DTYPES,
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    Control,
    Episode,
    Stats,
    Weights,
    make_weights,
    weights_hash,
)
from protocol.testing import random_episode
from tests.protocol.golden_messages import GOLDEN_DIR, golden_messages
from tests.protocol.helpers import SPEC

# ---------------------------------------------------------------- golden bytes


@pytest.mark.parametrize("kind", sorted(MESSAGE_TYPES))
def test_golden_bytes(kind):
    msg = golden_messages()[kind]
    golden = (GOLDEN_DIR / f"{kind}.bin").read_bytes()
    assert encode(msg) == golden, (
        f"the schema-{SCHEMA_VERSION} encoding of {kind!r} changed: bump SCHEMA_VERSION "
        "and regenerate with tests/protocol/make_golden.py"
    )
    back = decode(golden)
    assert type(back) is type(msg) and back == msg
    assert back.kind == kind and back.schema == SCHEMA_VERSION


def test_golden_covers_every_kind():
    assert set(golden_messages()) == set(MESSAGE_TYPES)
    assert {p.stem for p in GOLDEN_DIR.glob("*.bin")} == set(MESSAGE_TYPES)


def test_wire_layout_is_documented_form():
    # the map layout other implementations would rely on
    obj = msgpack.unpackb((GOLDEN_DIR / "episode.bin").read_bytes(), raw=False)
    assert list(obj) == sorted(obj)
    assert obj["schema"] == 3 and obj["kind"] == "episode" and obj["run"] == "golden-run"
    adj = obj["adjacency"]
    assert set(adj) == {"data", "dtype", "shape"} and adj["dtype"] == "bool"
    assert adj["shape"] == [4, 2, 2] and len(adj["data"]) == 2  # 16 bits, packed
    assert obj["rewards"]["data"] == np.array([-1, 0, 10.5], "<f4").tobytes()


# ---------------------------------------------------------------- round trips

names = st.text(min_size=1, max_size=12)
shapes = hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=5)


@st.composite
def any_array(draw):
    dtype = np.dtype(draw(st.sampled_from(DTYPES)))
    return draw(hnp.arrays(dtype, shapes))


@settings(max_examples=150, deadline=None)
@given(
    tensors=st.dictionaries(names, any_array(), max_size=5),
    version=st.integers(0, 2**63 - 1),
    run=st.text(max_size=20),
    step=st.integers(-(2**63), 2**64 - 1),
)
def test_weights_round_trip(tensors, version, run, step):
    w = make_weights(
        run=run, sender="learner", version=version, learner_step=step, env_steps=0, tensors=tensors
    )
    data = encode(w)
    back = decode(data)
    assert back == w  # dtype, shape and values (NaN == NaN) of every tensor
    assert encode(back) == data  # canonical: one encoding per message
    assert weights_hash(back.tensors) == w.hash
    for t in back.tensors.values():
        assert t.flags.writeable and t.flags.c_contiguous


@settings(max_examples=60, deadline=None)
@given(
    arrays=st.fixed_dictionaries({n: any_array() for n in Episode.ARRAYS}),
    ints=st.lists(st.integers(-(2**63), 2**63 - 1), min_size=6, max_size=6),
    ret=st.floats(allow_nan=False, allow_infinity=False),
    term=st.booleans(),
)
def test_episode_round_trip_any_arrays(arrays, ints, ret, term):
    # the codec carries any whitelisted array; shapes against the spec are validate's job
    ep = Episode(
        run="r",
        sender="actor/0",
        actor_id=ints[0],
        incarnation=ints[1],
        seq=ints[2],
        weights_version=ints[3],
        seed=ints[4],
        env_steps=ints[5],
        terminated=term,
        episode_return=ret,
        **arrays,
    )
    back = decode(encode(ep))
    assert back == ep


@settings(max_examples=30, deadline=None)
@given(T=st.integers(1, SPEC.max_steps), seed=st.integers(0, 2**32 - 1))
def test_valid_episode_round_trip(T, seed):
    ep = random_episode(SPEC, T, rng=seed)
    back = decode(encode(ep), run="test", expect=Episode)
    assert back == ep
    assert back.adjacency.dtype == np.bool_ and back.adjacency.shape == ep.adjacency.shape


def test_schedule_state_is_a_sorted_map_of_floats_and_old_weights_are_rejected():
    """Schema 3: Weights carry ``schedule_state`` (name -> float, keys sorted on the wire)
    where schema 2 had ``late_start``; a schema-2 message gets ``schema``, as any other
    version does, and one that carries a non-float or a non-finite value is rejected."""
    w = golden_messages()["weights"]
    obj = msgpack.unpackb(encode(w), raw=False)
    assert obj["schedule_state"] == {"a_rate": -0.5, "b_start": 240_000.0}
    assert list(obj["schedule_state"]) == ["a_rate", "b_start"] and "late_start" not in obj
    assert decode(encode(w)).schedule_state == w.schedule_state
    old = {k: v for k, v in obj.items() if k != "schedule_state"}
    old.update(schema=2, late_start=240_000)
    with pytest.raises(ProtocolError) as e:
        decode(msgpack.packb(old, use_bin_type=True))
    assert e.value.reason == errors.SCHEMA
    for bad, why in (
        ({"a": 1}, errors.BAD_TYPE),
        ({"a": "x"}, errors.BAD_TYPE),
        ({"a": float("nan")}, errors.NON_FINITE),
        ([1.0], errors.BAD_TYPE),
    ):
        with pytest.raises(ProtocolError) as e:
            decode(msgpack.packb({**obj, "schedule_state": bad}, use_bin_type=True))
        assert e.value.reason == why, bad
    with pytest.raises(ProtocolError) as e:
        encode(dataclasses.replace(w, schedule_state={"a": "x"}))
    assert e.value.reason == errors.BAD_TYPE


def test_big_endian_and_strided_arrays_encode_canonically():
    a = np.arange(12, dtype=">f4").reshape(3, 4)[:, ::2]
    w = make_weights(run="r", sender="l", version=0, learner_step=0, env_steps=0, tensors={"a": a})
    back = decode(encode(w))
    assert back.tensors["a"].dtype == np.dtype("float32")
    np.testing.assert_array_equal(back.tensors["a"], a)
    same = make_weights(
        run="r",
        sender="l",
        version=0,
        learner_step=0,
        env_steps=0,
        tensors={"a": np.ascontiguousarray(a, dtype="<f4")},
    )
    assert encode(same) == encode(w) and same.hash == w.hash


def test_hash_depends_on_names_dtypes_shapes_and_values():
    base = {"a": np.zeros((2, 3), np.float32)}
    h = weights_hash(base)
    assert weights_hash({"b": base["a"]}) != h
    assert weights_hash({"a": base["a"].reshape(3, 2)}) != h
    assert weights_hash({"a": base["a"].astype(np.float64)}) != h
    assert weights_hash({"a": base["a"] + 1}) != h
    assert weights_hash(dict(base)) == h


def test_encode_rejects_unencodable_fields():
    ctl = Control(run="r", sender="learner", command="stop")
    with pytest.raises(ProtocolError) as e:
        encode(dataclasses.replace(ctl, run=3))
    assert e.value.reason == errors.BAD_TYPE
    w = Weights(
        run="r",
        sender="l",
        version=0,
        learner_step=0,
        env_steps=0,
        hash="",
        tensors={"x": np.zeros(2, dtype=np.complex64)},
    )
    with pytest.raises(ProtocolError) as e:
        encode(w)
    assert e.value.reason == errors.BAD_DTYPE
    with pytest.raises(ProtocolError) as e:
        encode(dataclasses.replace(w, version=2**64, tensors={}))
    assert e.value.reason == errors.BAD_TYPE
    with pytest.raises(ProtocolError) as e:
        encode(object())
    assert e.value.reason == errors.KIND


def test_decode_expect_and_run_filters():
    data = encode(
        Stats(
            run="a",
            sender="actor/1",
            env_steps_per_s=1.0,
            episodes=1,
            mean_return=0.0,
            weights_version=0,
            queue_len=0,
        )
    )
    assert decode(data, run="a", expect=(Stats, Control)).episodes == 1
    with pytest.raises(ProtocolError) as e:
        decode(data, expect=Episode)
    assert e.value.reason == errors.KIND
    with pytest.raises(ProtocolError) as e:
        decode(data, run="b")
    assert e.value.reason == errors.RUN_ID


def test_message_equality_is_by_value():
    a, b = random_episode(SPEC, 3, rng=1), random_episode(SPEC, 3, rng=1)
    assert a == b
    b.rewards[0] += 1
    assert a != b
    assert a != dataclasses.replace(a, obs=a.obs.astype(np.float32))


def test_protocol_error_reasons_are_fixed():
    assert issubclass(ProtocolError, ValueError)
    assert ProtocolError(errors.SPEC, "x").reason == "spec"
    with pytest.raises(ValueError):
        ProtocolError("made_up")
    assert errors.REASONS == {
        "too_large",
        "not_msgpack",
        "schema",
        "kind",
        "missing_field",
        "bad_type",
        "bad_array",
        "bad_dtype",
        "bad_shape",
        "non_finite",
        "run_id",
        "sequence",
        "spec",
    }
