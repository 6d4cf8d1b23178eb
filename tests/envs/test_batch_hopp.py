"""The numba batch env against B independent reference envs, step for step."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ddfg.envs import BatchHOPredatorPrey, HOPredatorPrey

STAY, CATCH = 4, 5

CONFIGS = {
    "default": dict(),
    # Small and crowded: episodes end both ways (all prey caught, and at max_steps).
    "crowded": dict(
        grid_size=6,
        n_agents=8,
        n_prey=2,
        n_catchers=2,
        max_steps=10,
        time_penalty=-0.1,
        penalty=-0.5,
    ),
    "original": dict(
        grid_size=7,
        n_agents=8,
        n_prey=4,
        n_catchers=2,
        capture_neighbourhood=4,
        catch_neighbourhood=4,
        max_steps=40,
    ),
    "mixed_nb": dict(
        grid_size=6,
        n_agents=7,
        n_prey=3,
        n_catchers=2,
        capture_neighbourhood=4,
        catch_neighbourhood=8,
        max_steps=25,
    ),
    # the paper's code: moves into occupied cells are available (and fail)
    "crowded_unmasked": dict(
        grid_size=6,
        n_agents=8,
        n_prey=2,
        n_catchers=2,
        max_steps=10,
        mask_occupied=False,
    ),
    # the state also says who stands where (each agent's one-hot row and column)
    "crowded_positions": dict(
        grid_size=6,
        n_agents=8,
        n_prey=2,
        n_catchers=2,
        max_steps=10,
        state_positions=True,
    ),
}


def single_outputs(env, obs, infos):
    """Stack a single env's dict outputs like the batch env's: obs [N, D], avail [N, 6]."""
    names = env.possible_agents
    return (np.stack([obs[a] for a in names]), np.stack([infos[a]["action_mask"] for a in names]))


def choose(rng, avail):
    """Random actions from masks, catch preferred when available, and ~5% arbitrary actions
    (masked ones exercise the stay fallback). avail uint8 [B, N, 6] -> int64 [B, N]."""
    scores = rng.random(avail.shape) * avail
    scores[..., CATCH] *= 4.0
    actions = scores.argmax(-1)
    wild = rng.random(actions.shape) < 0.05
    actions[wild] = rng.integers(0, 6, size=int(wild.sum()))
    return actions


def random_placement(rng, g, n, p):
    cells = rng.choice(g * g, size=n + p, replace=False)
    pos = [(int(c) // g, int(c) % g) for c in cells]
    return pos[:n], pos[n:]


@pytest.mark.parametrize("name", list(CONFIGS))
def test_batch_equals_single_envs_step_for_step(name):
    kwargs = CONFIGS[name]
    n_envs, seed, steps = 5, 100, 300
    batch = BatchHOPredatorPrey(n_envs, seeds=seed, **kwargs)
    singles = [HOPredatorPrey(**kwargs) for _ in range(n_envs)]
    rng = np.random.default_rng(0)
    g, n, p = batch.grid_size, batch.n_agents, batch.n_prey

    obs, state, avail = batch.reset()
    for i, env in enumerate(singles):
        s_obs, s_avail = single_outputs(env, *env.reset(seed=seed + i))
        assert (obs[i] == s_obs).all() and (avail[i] == s_avail).all()
        assert (state[i] == env.state()).all()

    ends = {"term": 0, "trunc": 0, "capture": 0}
    for t in range(steps):
        actions = choose(rng, avail)
        obs, state, avail, reward, term, trunc = batch.step(actions)
        for i, env in enumerate(singles):
            out = env.step({f"agent_{j}": int(actions[i, j]) for j in range(n)})
            s_obs, s_rew, s_term, s_trunc, s_infos = out
            s_obs, s_avail = single_outputs(env, s_obs, s_infos)
            where = f"{name}: env {i}, step {t}"
            assert (obs[i] == s_obs).all(), where
            assert (avail[i] == s_avail).all(), where
            assert (state[i] == env.state()).all(), where
            assert reward[i] == np.float32(s_rew["agent_0"]), where
            assert term[i] == s_term["agent_0"] and trunc[i] == s_trunc["agent_0"], where
            ends["capture"] += s_rew["agent_0"] > 5
        done = term | trunc
        ends["term"] += int(term.sum())
        ends["trunc"] += int(trunc.sum())
        # Reset finished envs three ways: batch mask, exact placement, exact with a reseed.
        for i in np.flatnonzero(done):
            if i % 3 == 0:
                continue
            agents, prey = random_placement(rng, g, n, p)
            reseed = int(rng.integers(1 << 30)) if i % 3 == 2 else None
            obs, state, avail = batch.reset_to(int(i), agents, prey, seed=reseed)
            s_obs, s_avail = single_outputs(
                singles[i], *singles[i].reset(seed=reseed, options={"agents": agents, "prey": prey})
            )
            assert (obs[i] == s_obs).all() and (avail[i] == s_avail).all()
        by_mask = done & (np.arange(n_envs) % 3 == 0)
        if by_mask.any():
            obs, state, avail = batch.reset(by_mask)
            for i in np.flatnonzero(by_mask):
                s_obs, s_avail = single_outputs(singles[i], *singles[i].reset())
                assert (obs[i] == s_obs).all() and (avail[i] == s_avail).all()
                assert (state[i] == singles[i].state()).all()
    assert ends["capture"] > 0
    if name != "default":
        assert ends["term"] > 0 and ends["trunc"] > 0, ends


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_one_step_from_random_placements(data):
    g = data.draw(st.integers(3, 7), label="grid_size")
    n = data.draw(st.integers(1, min(9, g * g - 1)), label="n_agents")
    p = data.draw(st.integers(1, min(6, g * g - n)), label="n_prey")
    kwargs = dict(
        grid_size=g,
        n_agents=n,
        n_prey=p,
        n_catchers=data.draw(st.integers(1, 3), label="n_catchers"),
        capture_neighbourhood=data.draw(st.sampled_from([4, 8]), label="capture"),
        catch_neighbourhood=data.draw(st.sampled_from([4, 8]), label="catch"),
        obs_radius=data.draw(st.integers(0, 3), label="obs_radius"),
        mask_occupied=data.draw(st.booleans(), label="mask_occupied"),
        penalty=-0.75,
        time_penalty=-0.25,
        max_steps=2,
    )
    cells = data.draw(st.permutations(range(g * g)), label="cells")[: n + p]
    pos = [(c // g, c % g) for c in cells]
    agents, prey = pos[:n], pos[n:]
    seed = data.draw(st.integers(0, 2**32 - 1), label="seed")
    actions = np.array(
        data.draw(st.lists(st.integers(0, 5), min_size=n, max_size=n), label="actions")
    )

    single = HOPredatorPrey(**kwargs)
    s_obs, s_avail = single_outputs(
        single, *single.reset(seed=seed, options={"agents": agents, "prey": prey})
    )
    # Place the scene in env 1 of 3, so indexing by env is exercised too.
    batch = BatchHOPredatorPrey(3, seeds=[1, 2, 3], **kwargs)
    batch.reset()
    obs, _, avail = batch.reset_to(1, agents, prey, seed=seed)
    assert (obs[1] == s_obs).all() and (avail[1] == s_avail).all()
    batch_actions = np.full((3, n), STAY)
    batch_actions[1] = actions
    obs, state, avail, reward, term, trunc = batch.step(batch_actions)
    out = single.step({f"agent_{j}": int(a) for j, a in enumerate(actions)})
    s_obs, s_avail = single_outputs(single, out[0], out[4])
    assert (obs[1] == s_obs).all() and (avail[1] == s_avail).all()
    assert (state[1] == single.state()).all()
    assert reward[1] == np.float32(out[1]["agent_0"])
    assert term[1] == out[2]["agent_0"] and trunc[1] == out[3]["agent_0"]
    assert (batch.agent_positions[1] == single.agent_positions).all()
    assert (batch.prey_alive[1] == single.prey_alive).all()


def test_shapes_dtypes_and_attributes():
    batch = BatchHOPredatorPrey(4, seeds=0)
    assert (batch.n_envs, batch.n_agents, batch.n_actions) == (4, 9, 6)
    assert (batch.obs_dim, batch.state_dim, batch.episode_limit) == (50, 200, 200)
    obs, state, avail = batch.reset()
    assert obs.shape == (4, 9, 50) and obs.dtype == batch.obs_dtype == np.uint8
    assert state.shape == (4, 200) and state.dtype == batch.state_dtype == np.uint8
    assert avail.shape == (4, 9, 6) and avail.dtype == np.uint8
    out = batch.step(np.full((4, 9), STAY, dtype=np.int32))
    assert out[3].shape == (4,) and out[3].dtype == np.float32
    assert out[4].dtype == np.bool_ and out[5].dtype == np.bool_
    assert batch.alive().shape == (4, 9) and batch.alive().all()
    # Outputs are read-only views: writing to them fails loudly instead of corrupting state.
    with pytest.raises(ValueError):
        out[0][0, 0, 0] = 1


def test_seeds():
    a = BatchHOPredatorPrey(3, seeds=10)
    b = BatchHOPredatorPrey(3, seeds=[10, 11, 12])
    assert (a.reset()[1] == b.reset()[1]).all()
    single = HOPredatorPrey()
    single.reset(seed=12)
    assert (a.reset()[1][2] != single.state()).any()  # a second reset draws anew
    c = BatchHOPredatorPrey(3, seeds=10)
    assert (c.reset()[1][2] == single.state()).all()
    with pytest.raises(ValueError, match="seeds has 2 entries"):
        BatchHOPredatorPrey(3, seeds=[1, 2])


def test_reset_mask_only_touches_masked_envs():
    batch = BatchHOPredatorPrey(3, seeds=0)
    _, state, _ = batch.reset()
    before = state.copy()
    _, state, _ = batch.reset(np.array([False, True, False]))
    assert (state[0] == before[0]).all() and (state[2] == before[2]).all()
    assert (state[1] != before[1]).any()
    assert (batch.steps == 0).all()
    with pytest.raises(ValueError, match="mask must have shape"):
        batch.reset(np.ones(2, bool))


def test_step_errors():
    batch = BatchHOPredatorPrey(2, seeds=0, max_steps=1)
    with pytest.raises(RuntimeError, match="env 0 was never reset"):
        batch.step(np.full((2, 9), STAY))
    batch.reset()
    with pytest.raises(ValueError, match="shape"):
        batch.step(np.full((2, 8), STAY))
    with pytest.raises(ValueError, match="integers"):
        batch.step(np.full((2, 9), 4.0))
    bad = np.full((2, 9), STAY)
    bad[1, 3] = 7
    with pytest.raises(ValueError, match="env 1, agent_3: action 7 is not in 0..5"):
        batch.step(bad)
    _, _, _, _, _, trunc = batch.step(np.full((2, 9), STAY))
    assert trunc.all()
    with pytest.raises(RuntimeError, match="env 0 has finished"):
        batch.step(np.full((2, 9), STAY))


def test_masked_actions_stay_or_raise():
    agents = [(0, 0), (0, 1)]
    prey = [(9, 9)]
    kwargs = dict(n_agents=2, n_prey=1)
    batch = BatchHOPredatorPrey(1, seeds=0, **kwargs)
    batch.reset_to(0, agents, prey)
    batch.step(np.array([[3, 2]]))  # up into the wall, left into agent_0: both stay
    assert batch.agent_positions[0].tolist() == [[0, 0], [0, 1]]
    strict = BatchHOPredatorPrey(1, seeds=0, invalid_action="raise", **kwargs)
    strict.reset_to(0, agents, prey)
    with pytest.raises(ValueError, match="env 0, agent_1: action 2 is not available"):
        strict.step(np.array([[STAY, 2]]))
    with pytest.raises(ValueError, match="env index 3"):
        strict.reset_to(3, agents, prey)
    with pytest.raises(ValueError, match="outside"):
        strict.reset_to(0, [(0, 0), (0, 10)], prey)


def test_batch_capture_scene():
    # The three-catcher capture, directly in the batch env (env 0 catches, env 1 waits).
    batch = BatchHOPredatorPrey(2, seeds=0, n_agents=4, n_prey=2)
    for i in range(2):
        batch.reset_to(i, [(4, 5), (5, 4), (6, 6), (0, 0)], [(5, 5), (9, 9)])
    _, state, _, reward, term, trunc = batch.step(np.array([[CATCH] * 3 + [STAY], [STAY] * 4]))
    assert reward.tolist() == [10.0, 0.0]
    assert batch.prey_alive.tolist() == [[False, True], [True, True]]
    assert state[0, 100:].sum() == 1 and state[1, 100:].sum() == 2
    assert not term.any() and not trunc.any()


def test_original_variant():
    batch = BatchHOPredatorPrey.original(2, seeds=0)
    assert (batch.n_agents, batch.n_prey, batch.n_catchers) == (8, 8, 2)
    assert batch.capture_neighbourhood == batch.catch_neighbourhood == 4
    with pytest.raises(ValueError, match="penalty"):
        BatchHOPredatorPrey(2, penalty=1.0)
    with pytest.raises(ValueError, match="n_envs"):
        BatchHOPredatorPrey(0)


def test_unmasked_moves_into_occupied_cells_are_available_and_fail():
    """mask_occupied=False: only walls are masked; a move into an agent or a prey is
    available and leaves the mover where it was."""
    for env_cls in ("single", "batch"):
        kw = dict(grid_size=4, n_agents=2, n_prey=1, n_catchers=2, mask_occupied=False)
        agents, prey = [(0, 0), (0, 1)], [(1, 0)]
        if env_cls == "single":
            env = HOPredatorPrey(**kw)
            opts = {"agents": agents, "prey": prey}
            avail = single_outputs(env, *env.reset(seed=0, options=opts))[1]
        else:
            env = BatchHOPredatorPrey(1, seeds=0, **kw)
            env.reset()
            avail = env.reset_to(0, agents, prey, seed=0)[2][0]
        # agent 0 at the top-left corner: right (agent), down (prey) available; left, up walls
        assert list(avail[0, :4]) == [1, 1, 0, 0], (env_cls, avail)
        if env_cls == "single":
            env.step({"agent_0": 0, "agent_1": 4})
            assert tuple(env.agent_positions[0]) == (0, 0)
        else:
            env.step(np.array([[0, 4]]))
            assert tuple(env.agent_positions[0, 0]) == (0, 0)
    masked = BatchHOPredatorPrey(1, seeds=0, grid_size=4, n_agents=2, n_prey=1, n_catchers=2)
    masked.reset()
    assert list(masked.reset_to(0, agents, prey, seed=0)[2][0][0, :4]) == [0, 0, 0, 0]


def decoded_positions(state: np.ndarray, g: int, n: int) -> np.ndarray:
    """The agents' (row, col) read back from a state's who-stands-where block: [..., N, 2]."""
    block = state[..., 2 * g * g :].reshape(*state.shape[:-1], n, 2 * g)
    assert (block[..., :g].sum(-1) == 1).all() and (block[..., g:].sum(-1) == 1).all()
    return np.stack([block[..., :g].argmax(-1), block[..., g:].argmax(-1)], axis=-1)


def test_state_positions_say_who_stands_where_after_resets_and_steps():
    g, n = 10, 9
    plain = BatchHOPredatorPrey(3, seeds=7)
    env = BatchHOPredatorPrey(3, seeds=7, state_positions=True)
    assert (plain.state_dim, plain.agent_state_features) == (2 * g * g, 0)
    assert (env.state_dim, env.agent_state_features) == (2 * g * g + n * 2 * g, 2 * g)
    _, state, avail = env.reset()
    _, plain_state, _ = plain.reset()
    assert (state[:, : 2 * g * g] == plain_state).all()  # the grid is unchanged
    rng = np.random.default_rng(0)
    for _ in range(30):
        assert (decoded_positions(np.asarray(state), g, n) == env.agent_positions).all()
        _, state, avail, *_ = env.step(choose(rng, avail))
    env.reset_to(1, [(r, r) for r in range(n)], [(0, 9), (9, 0), (1, 8), (8, 1), (2, 7), (7, 2)])
    state = np.asarray(env._state)
    assert (decoded_positions(state[1], g, n) == [(r, r) for r in range(n)]).all()


def test_state_positions_must_be_a_bool():
    with pytest.raises(ValueError, match="state_positions must be true or false"):
        BatchHOPredatorPrey(1, state_positions="yes")
