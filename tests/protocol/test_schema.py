"""One episode schema (protocol.schema): the message, the actor's record, the validation,
the worker's recording buffers and the replay's storage all take its names, shapes and
dtypes, so a field is one name end to end."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from ddfg.spec import EnvSpec
from learner.replay import EpisodeReplay
from protocol import schema
from protocol.messages import Episode
from protocol.testing import random_episode
from protocol.validate import validate_episode

SPEC = schema.EpisodeSpec(3, 5, 4, 6, 7, "uint8", "float32", 10)
ENV = EnvSpec(3, 5, 4, 6, 10, "uint8", "float32")
NAMES = [f.name for f in schema.EPISODE_FIELDS]


def test_the_message_and_the_record_are_the_schemas_fields_in_order():
    header = ["run", "sender", "schema"]
    assert [f.name for f in dataclasses.fields(Episode)] == header + NAMES
    assert [f.name for f in dataclasses.fields(schema.EpisodeRecord)] == NAMES
    assert Episode.ARRAYS == schema.ARRAY_NAMES
    assert all(n in Episode.__doc__ for n in NAMES)  # the message documents every field


def test_shapes_follow_the_named_axes():
    shapes = SPEC.shapes(4)
    assert shapes["obs"] == ((5, 3, 4), "uint8") and shapes["state"] == ((5, 6), "float32")
    assert shapes["actions"] == ((4, 3), "int16") and shapes["rewards"] == ((4,), "float32")
    assert shapes["adjacency"] == ((5, 3, 7), "bool") and shapes["graph_logp"] == (
        (5, 7),
        "float32",
    )
    bufs = SPEC.allocate((2,))
    assert list(bufs) == list(schema.ARRAY_NAMES)
    assert bufs["obs"].shape == (2, 11, 3, 4) and bufs["actions"].shape == (2, 10, 3)


def test_a_record_becomes_a_valid_message_and_a_replay_slot_under_the_same_names():
    ep = random_episode(SPEC, 6, rng=1, max_order=2)
    rec = schema.EpisodeRecord(**{n: getattr(ep, n) for n in NAMES})
    msg = Episode.from_record(rec, run="test", sender="actor/0")
    assert msg == ep
    validate_episode(msg, SPEC, "test")
    rb = EpisodeReplay(4, ENV, SPEC.n_factors, store_logp=True)
    rb.insert(msg)
    assert set(rb.data) == set(schema.ARRAY_NAMES)
    batch = rb.batch(np.array([0]))
    for name in ("obs", "state", "adjacency", "graph_logp"):
        np.testing.assert_array_equal(getattr(batch, name)[0].numpy(), getattr(ep, name))
    np.testing.assert_array_equal(batch.actions[0].numpy(), ep.actions)
    # checkpoints keep the schema's names
    assert {"adjacency", "graph_logp", "weights_version"} <= set(rb.state_dict())


def test_a_replay_checkpoint_from_before_the_schema_names_loads():
    rb = EpisodeReplay(4, ENV, SPEC.n_factors, store_logp=True)
    for seq in range(3):
        rb.insert(random_episode(SPEC, 5 + seq, rng=seq, seq=seq, weights_version=seq + 1))
    state = rb.state_dict()
    old = {
        {"adjacency": "adj", "graph_logp": "logp", "weights_version": "version"}.get(k, k): v
        for k, v in state.items()
    }
    fresh = EpisodeReplay(4, ENV, SPEC.n_factors, store_logp=True)
    fresh.load_state_dict(old)
    for k, v in fresh.state_dict().items():
        if isinstance(v, torch.Tensor):
            assert torch.equal(v, state[k]), k
    assert fresh.weights_version[:3].tolist() == [1, 2, 3]


@pytest.mark.parametrize("field", ["avail", "alive"])
def test_the_masks_the_schema_calls_binary_are_checked(field):
    from protocol.errors import ProtocolError

    ep = random_episode(SPEC, 3, rng=0)
    getattr(ep, field)[0, 0] = 2
    with pytest.raises(ProtocolError, match=f"{field} holds values other than 0/1"):
        validate_episode(ep, SPEC, "test")
