"""An actor's flow control: it waits while ahead of its share of what the learner took, and
stops waiting only when the learner has taken nothing for longer than its rounds take (a
learner whose round takes longer than 5 s is busy, not starved: flooding it fills its
ingest queue, which then drops episodes)."""

from __future__ import annotations

import pytest

from actors.service import STARVED_S, ActorService
from ddfg import config as C

TINY = ["env.grid_size=5", "env.n_agents=3", "env.n_prey=2", "env.max_steps=15"]


def _actor_ahead_of(rounds_s: float, n_rounds: int = 5) -> tuple[ActorService, float]:
    """An actor (no transport: flow control only) that saw the learner's env steps move
    every ``rounds_s`` seconds and has sent far more than its share; -> (actor, the time
    of the learner's last move)."""
    cfg = C.load_config(None, TINY)
    actor = ActorService(cfg, 0, 0, transport=None)
    actor.actors_alive = {"0"}
    t = 1000.0
    for k in range(n_rounds):
        actor._note_learner_steps(60 * k, t)
        t += rounds_s
    t -= rounds_s
    actor.sent_steps = 60 * n_rounds + 10 * actor.slack(1)
    return actor, t


@pytest.mark.parametrize("rounds_s", [8.0, 20.0])
def test_a_slow_learner_is_waited_for_and_a_starved_one_is_not(rounds_s):
    actor, last = _actor_ahead_of(rounds_s)
    assert actor.ahead(now=last + 1.0)
    assert actor.ahead(now=last + STARVED_S + 1.0)  # one slow round: still busy
    assert actor.ahead(now=last + 2 * rounds_s)
    assert not actor.ahead(now=last + 3 * rounds_s + 1.0)  # nothing for 3 rounds: starved


def test_a_fast_learner_counts_as_starved_after_five_seconds():
    actor, last = _actor_ahead_of(0.5)
    assert actor.ahead(now=last + 1.0)
    assert actor.ahead(now=last + STARVED_S - 0.5)
    assert not actor.ahead(now=last + STARVED_S + 0.5)


def test_an_actor_within_its_share_never_waits():
    actor, last = _actor_ahead_of(8.0)
    actor.sent_steps = 60 * 4  # what the learner took since its base
    assert not actor.ahead(now=last + 1.0)
