"""SMAX (JaxMARL's StarCraft-like micromanagement) as a batch env: the optional extra [smax].

The paper runs SMAC maps 3s5z, 5m_vs_6m, 1c3s5z, 8m_vs_9m and MMM2; StarCraft II cannot be
installed everywhere, so SMAX stands in. What SMAX can build of that list (``SMAX_MAPS``):

- 3s5z, 5m_vs_6m: SMAX's own scenarios.
- 8m_vs_9m: 8 marines against 9, built here as an all-marine scenario (SMAX has none).
- 1c3s5z (a colossus) and MMM2 (medivacs): SMAX has neither unit; asking raises.
SMAX's other scenarios (3m, 2s3z, 8m, ...) work too by name.

The enemy is SMAX's heuristic AI (``HeuristicEnemySMAX``); the agents are the allies. All B
envs step in one jitted ``vmap`` of ``step_env`` (no auto-reset: ``reset(mask)`` as in
``BatchHOPredatorPrey``). Outputs, N allies, A = n_enemies + 5 actions:

- obs float32 [B, N, O] (SMAX's unit-list observation), state float32 [B, S] (its world state).
- avail uint8 [B, N, A]: SMAX's unit availability (moves, stop, the enemies in range); a dead
  ally can only stop (action 4), and ``alive()`` marks it dead.
- reward float32 [B]: the team reward (every ally gets the same: the enemy's normalised
  health loss plus the win bonus), i.e. the mean over allies.
- terminated: a team was eliminated; truncated: ``max_steps`` reached first.
- ``episode_metrics["battle_won"]`` float32 [B]: 1 when the last finished episode of env i
  ended with every enemy dead and an ally alive (the win rate is its mean over episodes).

Start-up is jax's compile (seconds per map and batch size), so: the batch is padded to a
multiple of ``PAD_TO`` envs (the pads stop and are dropped), and the actors' env and the
learner's evaluation env share one compile wherever their sizes round to the same multiple;
compiled functions persist on disk between processes (``compile_cache_dir``); each step's
outputs come back to the host as one array.

Needs ``jax`` and ``jaxmarl`` (``pip install 'ddfg[smax]'``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from ddfg.envs.base import StepBuffers, checked_actions

# The paper's SMAC maps and what SMAX makes of each (None: cannot be built).
SMAX_MAPS = {
    "3s5z": "3s5z",
    "5m_vs_6m": "5m_vs_6m",
    "8m_vs_9m": "8m_vs_9m (all marines, registered here)",
    "1c3s5z": None,
    "MMM2": None,
}
_MISSING_UNITS = {"1c3s5z": "a colossus", "MMM2": "medivacs (and SMAC's MMM2 layout)"}


def require_jaxmarl():
    """Import jax and jaxmarl, or raise ImportError saying how to install them."""
    try:
        import jax  # noqa: F401
        import jaxmarl  # noqa: F401
    except ImportError as e:
        raise ImportError(
            f"env.name=smax needs jax and jaxmarl (pip install 'ddfg[smax]'): "
            f"{getattr(e, 'name', None) or e} is not installed"
        ) from e


def scenario(map_name: str):
    """SMAX's Scenario for ``map_name`` (see ``SMAX_MAPS``)."""
    require_jaxmarl()
    import jax.numpy as jnp
    from jaxmarl.environments.smax import smax_env

    if map_name in _MISSING_UNITS:
        raise ValueError(
            f"SMAX cannot build map {map_name!r}: it has no {_MISSING_UNITS[map_name]}. Maps "
            f"of the paper it has: 3s5z, 5m_vs_6m, 8m_vs_9m"
        )
    table = smax_env.MAP_NAME_TO_SCENARIO
    if map_name == "8m_vs_9m" and map_name not in table:
        smax_env.register_scenario(
            "8m_vs_9m", smax_env.Scenario(jnp.zeros((17,), dtype=jnp.uint8), 8, 9, False, False)
        )
    if map_name not in table:
        raise ValueError(f"SMAX has no map {map_name!r}; known: {', '.join(sorted(table))}")
    return table[map_name]


PAD_TO = 8  # batches are padded to a multiple of this: one compile serves sizes 1..8, 9..16
STOP = 4  # SMAX's stop action: always available (a dead unit's only one); the pads take it


def padded_size(n_envs: int) -> int:
    """The batch size jax compiles for ``n_envs`` envs (the next multiple of ``PAD_TO``)."""
    return -(-int(n_envs) // PAD_TO) * PAD_TO


def compile_cache_dir(environ=None) -> str | None:
    """Where compiled SMAX functions persist between processes (jax's compilation cache).

    ``DDFG_JAX_CACHE``: a directory, or ``off`` (also ``0``, ``false``, empty) for none;
    unset: ``$XDG_CACHE_HOME/ddfg/jax`` (default ``~/.cache/ddfg/jax``). jax's own
    ``JAX_COMPILATION_CACHE_DIR``, when set, wins (``enable_compile_cache`` leaves it)."""
    env = os.environ if environ is None else environ
    value = env.get("DDFG_JAX_CACHE")
    if value is not None:
        return None if value.strip().lower() in ("", "0", "off", "false", "no") else value
    base = env.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "ddfg", "jax")


def enable_compile_cache() -> str | None:
    """Point jax's persistent compilation cache at ``compile_cache_dir()`` unless jax already
    has one (``JAX_COMPILATION_CACHE_DIR``) or it is off; returns the directory in use."""
    import jax

    current = jax.config.jax_compilation_cache_dir
    if current:
        return current
    path = compile_cache_dir()
    if path is None:
        return None
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:  # a read-only home: compile every time, as without the cache
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    return path


_COMPILED: dict = {}  # (map_name, max_steps, kwargs) -> (env, reset_where, step, reset_all)


def world_state_scale(smax) -> np.ndarray:
    """float32 [S]: the factor each entry of SMAX's world state is multiplied by (then
    clipped to [0, 1]) so that all lie in [0, 1] as SMAC's state does. SMAX gives positions
    in map units (0..32), weapon cooldowns in seconds that keep falling below 0 while a unit
    holds fire (to -10 within 40 steps) and the unit types as integers (0..5), where its
    observations are already in [0, 1]; the mixers' hypernetworks read the state and
    diverged on the raw one (QMIX on 3s5z: Q_tot about 60 within 20k env steps where an
    episode's return is below 2)."""
    feats = list(smax.own_features)
    n_units = smax.num_agents
    scale = np.ones(n_units * len(feats) + 2 * n_units, np.float32)
    cooldown = float(np.max(np.asarray(smax.unit_type_weapon_cooldowns)))
    for name, div in (
        ("position_x", smax.map_width),
        ("position_y", smax.map_height),
        ("weapon_cooldown", cooldown),
    ):
        scale[feats.index(name) : n_units * len(feats) : len(feats)] = 1.0 / div
    scale[n_units * len(feats) + n_units :] = 1.0 / max(1, smax.unit_type_bits - 1)
    return scale


def _compiled(map_name: str, max_steps: int, smax_kwargs: dict):
    """The SMAX env and its jitted batch functions, one set per configuration and process
    (jax caches the compilations per function and batch size, so every BatchSMAX of the
    same configuration and size after the first one starts without compiling)."""
    key = (map_name, max_steps, tuple(sorted((k, repr(v)) for k, v in smax_kwargs.items())))
    if key in _COMPILED:
        return _COMPILED[key]
    import jax
    import jax.numpy as jnp
    from jaxmarl.environments.smax.heuristic_enemy_smax_env import HeuristicEnemySMAX

    enable_compile_cache()

    # SMAX ends an episode one step after its max_steps; BatchSMAX truncates at max_steps.
    env = HeuristicEnemySMAX(scenario=scenario(map_name), max_steps=max_steps, **smax_kwargs)
    agents = list(env.agents)
    n = len(agents)

    world_scale = jnp.asarray(world_state_scale(env._env))

    def outputs(obs, state):
        """One env's obs, world state, avail and alive, flattened into one float32 row (one
        host transfer per batch; ``BatchSMAX._take`` splits it)."""
        avail = env.get_avail_actions(state)
        parts = [obs[a] for a in agents] + [jnp.clip(obs["world_state"] * world_scale, 0.0, 1.0)]
        parts += [avail[a] for a in agents] + [state.state.unit_alive[:n]]
        return jnp.concatenate([jnp.ravel(p).astype(jnp.float32) for p in parts])

    def reset_one(key):
        key, k = jax.random.split(key)
        obs, state = env.reset(k)
        return key, state, outputs(obs, state)

    def step_one(key, state, actions):
        key, k = jax.random.split(key)
        obs, state, rewards, dones, _ = env.step_env(
            k, state, {a: actions[i] for i, a in enumerate(agents)}
        )
        alive = state.state.unit_alive
        allies_dead, enemies_dead = ~jnp.any(alive[:n]), ~jnp.any(alive[n:])
        terminated = allies_dead | enemies_dead
        won = enemies_dead & ~allies_dead
        reward = jnp.mean(jnp.stack([rewards[a] for a in agents]))
        tail = jnp.stack([reward, terminated.astype(jnp.float32), won.astype(jnp.float32)])
        return key, state, jnp.concatenate([outputs(obs, state), tail])

    def reset_where(keys, states, mask):
        fresh = jax.vmap(reset_one)(keys)
        pick = jax.tree.map(
            lambda new, cur: jnp.where(mask.reshape((-1,) + (1,) * (new.ndim - 1)), new, cur),
            fresh[:2],
            (keys, states),
        )
        return (*pick, fresh[2])

    out = _COMPILED[key] = (
        env,
        jax.jit(reset_where),
        jax.jit(jax.vmap(step_one)),
        jax.vmap(reset_one),
    )
    return out


class BatchSMAX:
    """``n_envs`` SMAX envs (heuristic enemy) stepped together by one jitted vmap.

    seeds: None (seed 0), an int s (env i keyed s + i) or a sequence (one per env).
    Other keyword arguments go to ``HeuristicEnemySMAX`` (e.g. ``see_enemy_actions``).
    """

    obs_dtype = np.float32
    state_dtype = np.float32

    def __init__(
        self,
        n_envs: int,
        seeds: None | int | Sequence = None,
        *,
        map_name: str = "3s5z",
        max_steps: int = 100,
        **smax_kwargs,
    ):
        require_jaxmarl()
        import jax
        import jax.numpy as jnp

        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
        if int(max_steps) < 1:
            raise ValueError(f"max_steps={max_steps} must be >= 1")
        b = self.n_envs = int(n_envs)
        if seeds is None or isinstance(seeds, (int, np.integer)):
            seed_list = [(0 if seeds is None else int(seeds)) + i for i in range(b)]
        else:
            seed_list = [int(s) for s in seeds]
            if len(seed_list) != b:
                raise ValueError(f"seeds has {len(seed_list)} entries, expected n_envs = {b}")
        self.map_name = map_name
        self.episode_limit = int(max_steps)
        env, self._reset_where, self._step, reset_all = _compiled(
            map_name, self.episode_limit, smax_kwargs
        )
        self.env = env
        self.agents = list(env.agents)
        n = self.n_agents = len(self.agents)
        self.n_enemies = int(env.num_enemies)
        self.n_actions = int(env.action_spaces[self.agents[0]].n)
        self.obs_dim = int(env.obs_size)
        self.state_dim = int(env.state_size)
        # the pads (envs n_envs.. of the compiled batch) are keyed after the last env
        p = self._padded = padded_size(b)
        seed_list += [max(seed_list) + 1 + j for j in range(p - b)]
        self._keys = jnp.stack([jax.random.PRNGKey(s) for s in seed_list])
        # placeholder states (zeros of the right structure); the first reset replaces them
        shapes = jax.eval_shape(reset_all, self._keys)[1]
        self._states = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)
        out = StepBuffers(b, n, self.n_actions, self.obs_dim, self.state_dim, np.float32)
        self._obs, self._state, self._avail, self._alive = out.obs, out.state, out.avail, out.alive
        # the columns of a packed output row (see _compiled's outputs)
        widths = [n * self.obs_dim, self.state_dim, n * self.n_actions, n]
        self._cuts = np.cumsum(widths).tolist()
        self._acts = np.full((p, n), STOP, np.int32)  # the pads' rows stay STOP
        self._pads_ready = False  # the pads are reset with the first reset
        self._t = np.zeros(b, np.int64)
        self._done = np.ones(b, np.bool_)
        self._started = np.zeros(b, np.bool_)
        self._won = np.full(b, np.nan, np.float32)

    def alive(self) -> np.ndarray:
        return self._alive.copy()

    @property
    def episode_metrics(self) -> dict[str, np.ndarray]:
        """{"battle_won": float32 [B]}: each env's last finished episode (NaN: none yet)."""
        return {"battle_won": self._won.copy()}

    def _take(self, packed, rows=None) -> np.ndarray:
        """Copy one packed output (float32 [padded B, K], one host transfer) of the real envs
        (``rows``: bool [B], all if None) into the buffers; returns the columns past them."""
        b, n = self.n_envs, self.n_agents
        flat = np.asarray(packed)[:b]
        rows = slice(None) if rows is None else rows
        c0, c1, c2, c3 = self._cuts
        self._obs[rows] = flat[rows, :c0].reshape(-1, n, self.obs_dim)
        self._state[rows] = flat[rows, c0:c1]
        self._avail[rows] = flat[rows, c1:c2].reshape(-1, n, self.n_actions)
        self._alive[rows] = flat[rows, c2:c3]
        return flat[:, c3:]

    def reset(self, mask=None):
        """Reset the envs where mask (bool [B]) is True, all if None. Returns (obs, state,
        avail) for ALL envs (copies)."""

        m = np.ones(self.n_envs, np.bool_) if mask is None else np.asarray(mask, np.bool_)
        if m.shape != (self.n_envs,):
            raise ValueError(f"mask must have shape ({self.n_envs},), got {m.shape}")
        full = np.zeros(self._padded, np.bool_)
        full[: self.n_envs] = m
        full[self.n_envs :] = not self._pads_ready
        self._pads_ready = True
        # numpy arguments go straight to the jitted function (a jnp.asarray first would
        # dispatch one more computation per call)
        self._keys, self._states, packed = self._reset_where(self._keys, self._states, full)
        self._take(packed, rows=m)
        self._t[m] = 0
        self._done[m] = False
        self._started[m] = True
        return self._obs.copy(), self._state.copy(), self._avail.copy()

    def step(self, actions):
        """actions int [B, N] -> (obs, state, avail, reward, terminated, truncated)."""

        acts = checked_actions(actions, self._done, self._started, self.n_agents)
        ok = (acts >= 0) & (acts < self.n_actions)
        if ok.all():
            ok = np.take_along_axis(self._avail, acts[..., None].astype(np.intp), 2)[..., 0] > 0
        if not ok.all():
            i, k = (int(x) for x in np.argwhere(~ok)[0])
            raise ValueError(
                f"env {i}, {self.agents[k]}: action {int(acts[i, k])} is not available"
            )
        self._acts[: self.n_envs] = acts
        self._keys, self._states, packed = self._step(self._keys, self._states, self._acts)
        reward, term, won = self._take(packed).T
        self._t += 1
        term = term > 0.5
        trunc = ~term & (self._t >= self.episode_limit)
        done = term | trunc
        self._done |= done
        self._won[done] = won[done]
        return (
            self._obs.copy(),
            self._state.copy(),
            self._avail.copy(),
            reward.copy(),
            term,
            trunc,
        )
