"""B copies of HO-Predator-Prey stepped together; the rules run in one numba kernel.

The rules are those of ``ddfg.envs.hopp`` (read its module docstring), implemented here a
second time over an occupancy grid, so that the tests comparing the two are a real check.
Each env owns its own ``np.random.Generator`` and draws from it exactly what the single env
draws (placement ``choice(G*G, N+P, replace=False)``; per step ``random(N)`` then
``random(P)``, here as one ``random(N+P)`` into a preallocated row, which is the same
stream), so env ``i`` of a batch reproduces a single env with the same seed step for step.

Outputs are views of internal buffers, marked read-only: they are valid until the next
``step``/``reset``/``reset_to`` call, which overwrites them. Copy what you keep.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from ddfg.envs.base import StepBuffers, read_only
from ddfg.envs.hopp import (
    CAPTURE_REWARD,
    N_ACTIONS,
    ORIGINAL_PP,
    HOPPRules,
    position_features,
    validate_placement,
)

EMPTY, AGENT, PREY = 0, 1, 2
STAY, CATCH = 4, 5
# Action a in 0..3 moves by (_DR[a], _DC[a]): right, down, left, up.
_DR = (0, 1, 0, -1)
_DC = (1, 0, -1, 0)


@njit(cache=True)
def _adjacent(dr, dc, neighbourhood):
    """Is offset (dr, dc) in the 4- or 8-neighbourhood (the centre excluded)?"""
    dr, dc = abs(dr), abs(dc)
    if neighbourhood == 8:
        return max(dr, dc) == 1
    return dr + dc == 1


@njit(cache=True)
def _write_outputs(b, grid, apos, radius, catch_nb, mask_occ, obs, state, avail):
    """Fill obs[b] [N, obs_dim], state[b] [2*G*G], avail[b] [N, 6] from grid[b] [G, G].
    ``mask_occ``: a move into an occupied cell is masked (else only walls are)."""
    g = grid.shape[1]
    n = apos.shape[1]
    w = 2 * radius + 1
    area = w * w
    for r in range(g):
        for c in range(g):
            v = grid[b, r, c]
            state[b, r * g + c] = v == AGENT
            state[b, g * g + r * g + c] = v == PREY
    for i in range(n):
        r0 = apos[b, i, 0]
        c0 = apos[b, i, 1]
        for wr in range(w):
            r = r0 - radius + wr
            for wc in range(w):
                c = c0 - radius + wc
                v = EMPTY
                if 0 <= r < g and 0 <= c < g:
                    v = grid[b, r, c]
                obs[b, i, wr * w + wc] = v == AGENT
                obs[b, i, area + wr * w + wc] = v == PREY
        for a in range(4):
            r = r0 + _DR[a]
            c = c0 + _DC[a]
            inside = 0 <= r < g and 0 <= c < g
            avail[b, i, a] = inside and (not mask_occ or grid[b, r, c] == EMPTY)
        avail[b, i, STAY] = 1
        can_catch = False
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                r = r0 + dr
                c = c0 + dc
                if (
                    _adjacent(dr, dc, catch_nb)
                    and 0 <= r < g
                    and 0 <= c < g
                    and grid[b, r, c] == PREY
                ):
                    can_catch = True
        avail[b, i, CATCH] = can_catch


@njit(cache=True)
def _reset_kernel(
    mask, cells, grid, apos, ppos, palive, t, done, radius, catch_nb, mask_occ, obs, state, avail
):
    """Place env b (where mask[b]) from cells[b] [N+P] (flat cell indices, agents first)."""
    n = apos.shape[1]
    p = ppos.shape[1]
    g = grid.shape[1]
    for b in range(mask.shape[0]):
        if not mask[b]:
            continue
        grid[b, :, :] = EMPTY
        for i in range(n):
            apos[b, i, 0] = cells[b, i] // g
            apos[b, i, 1] = cells[b, i] % g
            grid[b, apos[b, i, 0], apos[b, i, 1]] = AGENT
        for k in range(p):
            ppos[b, k, 0] = cells[b, n + k] // g
            ppos[b, k, 1] = cells[b, n + k] % g
            grid[b, ppos[b, k, 0], ppos[b, k, 1]] = PREY
            palive[b, k] = True
        t[b] = 0
        done[b] = False
        _write_outputs(b, grid, apos, radius, catch_nb, mask_occ, obs, state, avail)


@njit(cache=True)
def _first_bad_action(actions, avail, check_mask):
    """Flat index b*N+i of the first action outside 0..5 (or masked, if check_mask), or -1."""
    bsz, n = actions.shape
    for b in range(bsz):
        for i in range(n):
            a = actions[b, i]
            if a < 0 or a >= 6:
                return b * n + i
            if check_mask and avail[b, i, a] == 0:
                return b * n + i
    return -1


@njit(cache=True)
def _step_kernel(
    actions,
    rand,
    grid,
    apos,
    ppos,
    palive,
    t,
    done,
    n_catchers,
    capture_nb,
    catch_nb,
    mask_occ,
    penalty,
    time_penalty,
    capture_reward,
    max_steps,
    radius,
    obs,
    state,
    avail,
    reward,
    terminated,
    truncated,
):
    """One step of every env. actions int64 [B, N]; rand float64 [B, N+P] (move-order keys,
    then one uniform per prey). Updates the state arrays and all outputs in place."""
    bsz, n = actions.shape
    p = ppos.shape[1]
    g = grid.shape[1]
    act = np.empty(n, np.int64)
    order = np.empty(n, np.int64)
    captured = np.empty(p, np.bool_)
    for b in range(bsz):
        # Masked actions become stay (the single env's invalid_action="stay").
        for i in range(n):
            a = actions[b, i]
            act[i] = a if avail[b, i, a] else STAY

        # (1) Captures, judged before anything moves; rewards summed in prey order.
        r_sum = 0.0
        for k in range(p):
            captured[k] = False
            if not palive[b, k]:
                continue
            count = 0
            for i in range(n):
                if act[i] == CATCH and _adjacent(
                    apos[b, i, 0] - ppos[b, k, 0], apos[b, i, 1] - ppos[b, k, 1], capture_nb
                ):
                    count += 1
            if count >= n_catchers:
                captured[k] = True
                r_sum += capture_reward
            elif count >= 1:
                r_sum += penalty
        for k in range(p):
            if captured[k]:
                palive[b, k] = False
                grid[b, ppos[b, k, 0], ppos[b, k, 1]] = EMPTY

        # (2) Move order: stable insertion sort of the keys, equal to np.argsort(stable).
        for i in range(n):
            cur = i
            j = i
            while j > 0 and rand[b, order[j - 1]] > rand[b, cur]:
                order[j] = order[j - 1]
                j -= 1
            order[j] = cur
        for idx in range(n):
            i = order[idx]
            a = act[i]
            if a < STAY:
                r = apos[b, i, 0] + _DR[a]
                c = apos[b, i, 1] + _DC[a]
                if 0 <= r < g and 0 <= c < g and grid[b, r, c] == EMPTY:
                    grid[b, apos[b, i, 0], apos[b, i, 1]] = EMPTY
                    grid[b, r, c] = AGENT
                    apos[b, i, 0] = r
                    apos[b, i, 1] = c

        # (3) Prey: the floor(u*f)-th of the f free cells in the order right, down, left, up.
        any_alive = False
        for k in range(p):
            if not palive[b, k]:
                continue
            any_alive = True
            r0 = ppos[b, k, 0]
            c0 = ppos[b, k, 1]
            f = 0
            for a in range(4):
                r = r0 + _DR[a]
                c = c0 + _DC[a]
                if 0 <= r < g and 0 <= c < g and grid[b, r, c] == EMPTY:
                    f += 1
            if f == 0:
                continue
            j = int(rand[b, n + k] * f)
            for a in range(4):
                r = r0 + _DR[a]
                c = c0 + _DC[a]
                if 0 <= r < g and 0 <= c < g and grid[b, r, c] == EMPTY:
                    if j == 0:
                        grid[b, r0, c0] = EMPTY
                        grid[b, r, c] = PREY
                        ppos[b, k, 0] = r
                        ppos[b, k, 1] = c
                        break
                    j -= 1

        # (4) Time penalty and the episode's end.
        r_sum += time_penalty
        t[b] += 1
        terminated[b] = not any_alive
        truncated[b] = any_alive and t[b] >= max_steps
        done[b] = terminated[b] or truncated[b]
        reward[b] = r_sum
        _write_outputs(b, grid, apos, radius, catch_nb, mask_occ, obs, state, avail)


def _copy_of(attr: str, doc: str) -> property:
    """A read-only property returning a copy of ``self.<attr>``."""
    return property(lambda self: getattr(self, attr).copy(), doc=f"{doc} (a copy)")


class BatchHOPredatorPrey:
    """``n_envs`` HO-Predator-Prey envs stepped together (no auto-reset).

    seeds: None (fresh entropy each), int s (env i seeded s + i) or a sequence (one per env).
    Other keyword arguments are those of ``HOPredatorPrey`` (render_mode excepted).

    Shapes (B = n_envs, N = n_agents, A = 6): obs uint8 [B, N, obs_dim], state uint8
    [B, state_dim], avail uint8 [B, N, A], reward float32 [B], terminated / truncated bool [B].
    All returned arrays are read-only views of internal buffers, overwritten by the next call.
    """

    n_actions = N_ACTIONS
    obs_dtype = np.uint8
    state_dtype = np.uint8

    def __init__(
        self,
        n_envs: int,
        seeds: None | int | Sequence = None,
        *,
        rules: HOPPRules | None = None,
        **settings,
    ):
        """``rules`` or its fields as keywords (``BatchHOPredatorPrey(4, n_agents=3)``)."""
        rules = HOPPRules.of(rules, settings)
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
        b = self.n_envs = int(n_envs)
        rules.apply(self)
        n, p, g = self.n_agents, self.n_prey, self.grid_size
        self.episode_limit = self.max_steps
        self.obs_dim = 2 * (2 * self.obs_radius + 1) ** 2

        if seeds is None or isinstance(seeds, (int, np.integer)):
            seed_list = [None if seeds is None else int(seeds) + i for i in range(b)]
        else:
            seed_list = list(seeds)
            if len(seed_list) != b:
                raise ValueError(f"seeds has {len(seed_list)} entries, expected n_envs = {b}")
        self._rngs = [np.random.default_rng(s) for s in seed_list]

        # Simulation state.
        self._grid = np.zeros((b, g, g), np.int8)
        self._apos = np.zeros((b, n, 2), np.int64)
        self._ppos = np.zeros((b, p, 2), np.int64)
        self._palive = np.zeros((b, p), np.bool_)
        self._t = np.zeros(b, np.int64)
        self._done = np.ones(b, np.bool_)
        self._started = np.zeros(b, np.bool_)
        # Scratch: per-step uniforms (one row per env, filled in place) and reset cells.
        self._rand = np.zeros((b, n + p), np.float64)
        self._rand_rows = list(self._rand)
        self._cells = np.zeros((b, n + p), np.int64)
        self._all = np.ones(b, np.bool_)
        # Outputs, and read-only views of them handed to callers.
        out = StepBuffers(b, n, N_ACTIONS, self.obs_dim, self.state_dim, np.uint8)
        self._obs, self._state, self._avail = out.obs, out.state, out.avail
        self._reward, self._terminated, self._truncated = out.reward, out.terminated, out.truncated
        self._views = out.views
        out.alive[:] = True
        self._alive = read_only(out.alive)

    @classmethod
    def original(cls, n_envs: int, seeds=None, **overrides) -> BatchHOPredatorPrey:
        """DCG's original predator-prey (see ``HOPredatorPrey.original``)."""
        return cls(n_envs, seeds, **{**ORIGINAL_PP, **overrides})

    # -- views for tests and tools (copies) ------------------------------------------------
    agent_positions = _copy_of("_apos", "int64 [B, N, 2].")
    prey_positions = _copy_of("_ppos", "int64 [B, P, 2]; captured prey keep their last position.")
    prey_alive = _copy_of("_palive", "bool [B, P].")
    steps = _copy_of("_t", "int64 [B]: steps taken in each env's current episode.")

    def alive(self) -> np.ndarray:
        """bool [B, N]; always all True (HO-PP agents never die), for the generic interface."""
        return self._alive

    # -- episode control ---------------------------------------------------------------
    def _world(self) -> tuple[np.ndarray, ...]:
        """The kernels' state arrays: grid, agent and prey positions, prey alive, t, done."""
        return self._grid, self._apos, self._ppos, self._palive, self._t, self._done

    def _reset_masked(self, mask: np.ndarray):
        _reset_kernel(
            mask,
            self._cells,
            *self._world(),
            self.obs_radius,
            self.catch_neighbourhood,
            self.mask_occupied,
            self._obs,
            self._state,
            self._avail,
        )
        self._write_positions()
        self._started |= mask
        return self._views[:3]

    def _write_positions(self) -> None:
        """The state's who-stands-where block (``state_positions``), after the kernels."""
        if self.state_positions:
            g = self.grid_size
            position_features(self._apos, g, self._state[:, 2 * g * g :])

    def reset(self, mask=None):
        """Reset the envs where mask (bool [B]) is True, all if None, each from its own
        generator. Returns (obs, state, avail) for ALL envs."""
        if mask is None:
            mask = self._all
        else:
            mask = np.asarray(mask, dtype=np.bool_)
            if mask.shape != (self.n_envs,):
                raise ValueError(f"mask must have shape ({self.n_envs},), got {mask.shape}")
        cells = self.grid_size**2
        for b in np.flatnonzero(mask):
            self._cells[b] = self._rngs[b].choice(
                cells, size=self.n_agents + self.n_prey, replace=False
            )
        return self._reset_masked(mask)

    def reset_to(self, i: int, agents, prey, seed=None):
        """Reset env i with every entity placed exactly (as ``HOPredatorPrey.reset(options)``;
        no random draw). ``seed`` reseeds env i's generator first. Returns (obs, state, avail)
        for all envs."""
        if not 0 <= i < self.n_envs:
            raise ValueError(f"env index {i} is not in 0..{self.n_envs - 1}")
        agent_cells, prey_cells = validate_placement(
            {"agents": agents, "prey": prey}, self.grid_size, self.n_agents, self.n_prey
        )
        if seed is not None:
            self._rngs[i] = np.random.default_rng(seed)
        g = self.grid_size
        self._cells[i] = [r * g + c for r, c in agent_cells + prey_cells]
        mask = np.zeros(self.n_envs, np.bool_)
        mask[i] = True
        return self._reset_masked(mask)

    def step(self, actions):
        """actions int [B, N] -> (obs, state, avail, reward, terminated, truncated).

        An action outside 0..5 raises ValueError; a masked one is executed as stay (or raises,
        with invalid_action="raise"). Stepping a finished env raises RuntimeError.
        """
        acts = np.asarray(actions)
        if acts.shape != (self.n_envs, self.n_agents):
            raise ValueError(
                f"actions must have shape ({self.n_envs}, {self.n_agents}), got {acts.shape}"
            )
        if acts.dtype != np.int64:
            if not np.issubdtype(acts.dtype, np.integer):
                raise ValueError(f"actions must be integers, got dtype {acts.dtype}")
            acts = acts.astype(np.int64)
        if self._done.any():
            b = int(np.flatnonzero(self._done)[0])
            why = "was never reset" if not self._started[b] else "has finished"
            raise RuntimeError(f"env {b} {why}; reset it before stepping")
        bad = _first_bad_action(acts, self._avail, self.invalid_action == "raise")
        if bad >= 0:
            b, i = divmod(bad, self.n_agents)
            a = int(acts[b, i])
            why = "is not in 0..5" if not 0 <= a < N_ACTIONS else "is not available (masked)"
            raise ValueError(f"env {b}, agent_{i}: action {a} {why}")
        # Each env's own stream, as the single env draws it (random(N) then random(P)).
        for rng, row in zip(self._rngs, self._rand_rows):
            rng.random(out=row)
        _step_kernel(
            acts,
            self._rand,
            *self._world(),
            self.n_catchers,
            self.capture_neighbourhood,
            self.catch_neighbourhood,
            self.mask_occupied,
            self.penalty,
            self.time_penalty,
            CAPTURE_REWARD,
            self.max_steps,
            self.obs_radius,
            self._obs,
            self._state,
            self._avail,
            self._reward,
            self._terminated,
            self._truncated,
        )
        self._write_positions()
        return self._views
