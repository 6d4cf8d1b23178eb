"""validate_episode, SequenceTracker and validate_weights, one rule at a time."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest

from protocol import errors
from protocol.errors import ProtocolError
from protocol.messages import SCHEMA_VERSION, Control, Episode, make_weights
from protocol.testing import random_episode
from protocol.validate import EpisodeSpec, SequenceTracker, validate_episode, validate_weights
from tests.protocol.helpers import SPEC

RUN = "test"


def reason(fn, *args, **kw) -> str:
    with pytest.raises(ProtocolError) as e:
        fn(*args, **kw)
    return e.value.reason


@pytest.fixture
def ep() -> Episode:
    return random_episode(SPEC, 5, rng=3, run=RUN)


def test_valid_episodes_pass():
    for T in (1, 2, SPEC.max_steps):
        validate_episode(random_episode(SPEC, T, rng=T, run=RUN), SPEC, RUN)
    f_spec = dataclasses.replace(SPEC, obs_dtype="float32", state_dtype="uint8")
    validate_episode(random_episode(f_spec, 4, rng=0, run=RUN), f_spec, RUN)


def test_header_checks(ep):
    assert (
        reason(validate_episode, Control(run=RUN, sender="x", command="stop"), SPEC, RUN)
        == errors.KIND
    )
    assert reason(validate_episode, ep, SPEC, "other") == errors.RUN_ID
    validate_episode(dataclasses.replace(ep, run="other"), SPEC, None)  # run check skipped
    assert (
        reason(validate_episode, dataclasses.replace(ep, schema=SCHEMA_VERSION + 1), SPEC, RUN)
        == errors.SCHEMA
    )
    assert reason(validate_episode, dataclasses.replace(ep, seq=-1), SPEC, RUN) == errors.SPEC
    assert reason(validate_episode, dataclasses.replace(ep, seq=1.0), SPEC, RUN) == errors.BAD_TYPE


@pytest.mark.parametrize("T", [0, SPEC.max_steps + 1])
def test_length_bounds(T):
    ep = random_episode(SPEC, max(T, 1), rng=0, run=RUN)
    ep = dataclasses.replace(ep, env_steps=T) if T == 0 else ep
    assert reason(validate_episode, ep, SPEC, RUN) == errors.SPEC


@pytest.mark.parametrize("name", Episode.ARRAYS)
def test_each_array_shape_and_dtype(ep, name):
    a = getattr(ep, name)
    assert (
        reason(validate_episode, dataclasses.replace(ep, **{name: a[:-1]}), SPEC, RUN)
        == errors.BAD_SHAPE
    )
    other = np.float64 if a.dtype != np.float64 else np.float32
    assert (
        reason(validate_episode, dataclasses.replace(ep, **{name: a.astype(other)}), SPEC, RUN)
        == errors.BAD_DTYPE
    )
    assert (
        reason(validate_episode, dataclasses.replace(ep, **{name: a.tolist()}), SPEC, RUN)
        == errors.BAD_TYPE
    )


def test_T_must_agree_with_the_arrays(ep):
    assert (
        reason(validate_episode, dataclasses.replace(ep, env_steps=4), SPEC, RUN)
        == errors.BAD_SHAPE
    )


@pytest.mark.parametrize("name", ["rewards", "graph_logp", "state"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite(ep, name, bad):
    getattr(ep, name).reshape(-1)[1] = bad
    assert reason(validate_episode, ep, SPEC, RUN) == errors.NON_FINITE


def test_non_finite_float_obs():
    spec = dataclasses.replace(SPEC, obs_dtype="float32")
    ep = random_episode(spec, 3, rng=0, run=RUN)
    ep.obs[2, 1, 0] = np.nan
    assert reason(validate_episode, ep, spec, RUN) == errors.NON_FINITE
    ep = random_episode(spec, 3, rng=0, run=RUN)
    assert (
        reason(validate_episode, dataclasses.replace(ep, episode_return=float("inf")), spec, RUN)
        == errors.NON_FINITE
    )


def test_actions_range_and_availability(ep):
    bad = ep.actions.copy()
    bad[2, 1] = SPEC.n_actions
    assert reason(validate_episode, dataclasses.replace(ep, actions=bad), SPEC, RUN) == errors.SPEC
    bad[2, 1] = -1
    assert reason(validate_episode, dataclasses.replace(ep, actions=bad), SPEC, RUN) == errors.SPEC
    avail = ep.avail.copy()
    avail[3, 2, ep.actions[3, 2]] = 0
    assert reason(validate_episode, dataclasses.replace(ep, avail=avail), SPEC, RUN) == errors.SPEC
    # the last step's mask has no action to check against: anything 0/1 goes
    avail = ep.avail.copy()
    avail[-1] = 0
    validate_episode(dataclasses.replace(ep, avail=avail), SPEC, RUN)


def test_masks_are_binary(ep):
    for name in ("avail", "alive"):
        a = getattr(ep, name).copy()
        a.reshape(-1)[-1] = 2
        assert (
            reason(validate_episode, dataclasses.replace(ep, **{name: a}), SPEC, RUN) == errors.SPEC
        )


def test_empty_factor_column(ep):
    adj = ep.adjacency.copy()
    adj[ep.env_steps, :, 2] = False  # also the final step counts
    assert (
        reason(validate_episode, dataclasses.replace(ep, adjacency=adj), SPEC, RUN) == errors.SPEC
    )


def test_no_factors_is_allowed():
    spec = dataclasses.replace(SPEC, n_factors=0)
    validate_episode(random_episode(spec, 3, rng=0, run=RUN), spec, RUN)


def test_spec_checks_its_arguments():
    with pytest.raises(ValueError):
        dataclasses.replace(SPEC, obs_dtype="int32")
    with pytest.raises(ValueError):
        dataclasses.replace(SPEC, max_steps=0)
    assert dataclasses.replace(SPEC, obs_dtype=np.float32).obs_dtype == "float32"

    class Env:
        n_agents, n_actions, obs_dim, state_dim, episode_limit = 9, 6, 25, 40, 200
        obs_dtype, state_dtype = "uint8", "uint8"

    assert EpisodeSpec.of(Env, 8) == EpisodeSpec(9, 6, 25, 40, 8, "uint8", "uint8", 200)


# ---------------------------------------------------------------- sequence numbers


def test_sequence_tracker():
    tr = SequenceTracker()
    assert tr.accept(1, 0, 0) == 0
    assert tr.accept(1, 0, 1) == 0
    assert tr.accept(1, 0, 5) == 3  # three episodes lost in between
    for replay in (5, 4, 0):
        assert reason(tr.accept, 1, 0, replay) == errors.SEQUENCE
    assert tr.accept(2, 0, 5) == 0  # actors are independent
    assert tr.accept(1, 1, 0) == 0  # a restarted actor starts again
    assert reason(tr.accept, 1, 0, 100) == errors.SEQUENCE  # the old incarnation is stale
    tr.forget(1)
    assert tr.accept(1, 0, 0) == 0


def test_sequence_tracker_from_episodes_and_threads():
    tr = SequenceTracker()
    ep = random_episode(SPEC, 2, rng=0, run=RUN, actor_id=4, incarnation=2, seq=9)
    assert tr.accept_episode(ep) == 0
    assert reason(tr.accept_episode, ep) == errors.SEQUENCE
    # concurrent deliveries of the same seqs: each is accepted exactly once
    accepted = []

    def worker():
        for s in range(10, 210):
            try:
                tr.accept(4, 2, s)
                accepted.append(s)
            except ProtocolError:
                pass

    threads = [threading.Thread(target=worker) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(accepted) == len(set(accepted)) and max(accepted) == 209


# ---------------------------------------------------------------- weights


def _w(**tensors):
    return make_weights(
        run=RUN,
        sender="learner",
        version=3,
        learner_step=10,
        env_steps=99,
        tensors=tensors or {"w": np.ones((2, 3), np.float32)},
    )


def test_validate_weights():
    w = _w()
    validate_weights(w, {"w": (2, 3)}, run_id=RUN)
    assert reason(validate_weights, w, {"w": (3, 2)}) == errors.BAD_SHAPE
    assert reason(validate_weights, w, {"w": (2, 3), "b": (3,)}) == errors.SPEC
    assert reason(validate_weights, w, {}) == errors.SPEC
    assert reason(validate_weights, w, run_id="other") == errors.RUN_ID
    w.tensors["w"][0, 0] = 2.0  # tampered after hashing
    assert reason(validate_weights, w) == errors.BAD_ARRAY
    assert reason(validate_weights, dataclasses.replace(_w(), hash="0" * 64)) == errors.BAD_ARRAY
    nan = _w(w=np.array([1.0, np.nan], np.float32))
    assert reason(validate_weights, nan) == errors.NON_FINITE
    assert reason(validate_weights, dataclasses.replace(_w(), version=-1)) == errors.SPEC
    # schedule_state: an opaque map of names to finite floats (what it means is ddfg's)
    validate_weights(dataclasses.replace(_w(), schedule_state={}))
    validate_weights(dataclasses.replace(_w(), schedule_state={"a": -1.0, "b": 7e5}))
    state = dataclasses.replace(_w(), schedule_state={"a": 1})
    assert reason(validate_weights, state) == errors.BAD_TYPE
    state = dataclasses.replace(_w(), schedule_state={3: 1.0})
    assert reason(validate_weights, state) == errors.BAD_TYPE
    state = dataclasses.replace(_w(), schedule_state={"a": float("inf")})
    assert reason(validate_weights, state) == errors.NON_FINITE
    assert reason(validate_weights, random_episode(SPEC, 1, run=RUN)) == errors.KIND
