"""HO-Predator-Prey (the DDFG paper's higher-order predator-prey) as a PettingZoo ParallelEnv.

This is the *reference* implementation: plain Python over lists of positions, written for
reading, not speed. ``ddfg.envs.batch_hopp`` implements the same rules independently in numba;
the tests step both side by side and require identical outputs.

Rules, in the order a step applies them (positions are ``(row, col)``, row 0 at the top):

1. Captures. For each live prey, count the agents choosing *catch* inside its capture
   neighbourhood (8 = surrounding cells incl. diagonals, 4 = orthogonal only). A count of at
   least ``n_catchers`` captures it (+10, prey removed); a count of 1 .. n_catchers-1 adds
   ``penalty`` once for that prey. One agent may count for several prey. Captured prey leave
   the grid before anything moves.
2. Agents choosing a move go one at a time in a random order; a move into a wall, an agent or
   a live prey fails (the agent stays). Such moves are masked (``mask_occupied=False``:
   only moves into walls are, as in the paper's code).
3. Each live prey, in index order, moves to a uniformly random free orthogonal cell.
4. ``time_penalty`` is added every step. All agents receive the same team reward.

Random numbers (shared exactly with the batch env): placement ``rng.choice(G*G, N+P,
replace=False)``; every step ``keys = rng.random(N)`` then ``u = rng.random(P)``, always both.

An action that the mask marks unavailable is executed as *stay* by default
(``invalid_action="stay"``); ``invalid_action="raise"`` makes it a ValueError instead.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Literal

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

RIGHT, DOWN, LEFT, UP, STAY, CATCH = range(6)
N_ACTIONS = 6
CAPTURE_REWARD = 10.0
# Action index -> (d_row, d_col); prey scan their free cells in this same order.
MOVES = ((0, 1), (1, 0), (0, -1), (-1, 0))
ORTHOGONAL = MOVES
DIAGONAL = ((1, 1), (1, -1), (-1, 1), (-1, -1))
INVALID_ACTION_MODES = ("stay", "raise")

# DCG's original predator-prey (the `pp` env name): pairs catch, orthogonal adjacency only.
ORIGINAL_PP = dict(
    n_agents=8, n_prey=8, n_catchers=2, capture_neighbourhood=4, catch_neighbourhood=4
)

CELL_PX = 20
_BACKGROUND = (255, 255, 255)
_GRID_LINE = (200, 200, 200)
_AGENT_RGB = (40, 90, 220)
_PREY_RGB = (220, 40, 40)


def _is_int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


@dataclass
class HOPPRules:
    """HO-PP's settings, the one place they are spelled: the single and the batch env take
    them (as keywords or ``rules=``), and ``env.*`` of a ``hopp``/``pp`` config is this
    plus the common env keys (``ddfg.envs.registry``)."""

    grid_size: int = 10
    n_agents: int = 9
    n_prey: int = 6
    n_catchers: int = 3
    penalty: float = -1.0
    """Added once per prey that 1 .. n_catchers-1 agents try to catch."""
    time_penalty: float = 0.0
    max_steps: int = 200
    obs_radius: int = 2
    capture_neighbourhood: Literal[4, 8] = 8
    """Cells around a prey whose catching agents count (8: with diagonals)."""
    catch_neighbourhood: Literal[4, 8] = 8
    """Cells around an agent where a prey makes catch available."""
    mask_occupied: bool = True
    """A move into an occupied cell is masked; false: only moves into walls are (an
    occupied target makes the move fail, as in the paper's code)."""
    invalid_action: Literal["stay", "raise"] = "stay"
    """An unavailable action is executed as stay, or raises ValueError."""
    state_positions: bool = False
    """The state also says who stands where: after the grid, each agent's row and column
    one-hot (N x 2G entries, agent order; ``agent_state_features`` = 2G). The grid alone
    has no identities, so without it the graph policy cannot tell which agents are near
    each other (experiments/log.md §4.17). Observations are unchanged."""

    def check(self) -> HOPPRules:
        """Raise ValueError naming the first bad setting; else the rules with plain Python
        numbers (numpy scalars converted)."""
        ints = {
            k: getattr(self, k)
            for k in (
                "grid_size",
                "n_agents",
                "n_prey",
                "n_catchers",
                "max_steps",
                "obs_radius",
                "capture_neighbourhood",
                "catch_neighbourhood",
            )
        }
        for name, value in ints.items():
            if not _is_int(value):
                raise ValueError(f"{name} must be an integer, got {value!r}")
        for name, low in (
            ("grid_size", 1),
            ("n_agents", 1),
            ("n_prey", 1),
            ("n_catchers", 1),
            ("max_steps", 1),
            ("obs_radius", 0),
        ):
            if ints[name] < low:
                raise ValueError(f"{name} must be >= {low}, got {ints[name]}")
        for name in ("mask_occupied", "state_positions"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        for name in ("capture_neighbourhood", "catch_neighbourhood"):
            if ints[name] not in (4, 8):
                raise ValueError(f"{name} must be 4 or 8, got {ints[name]}")
        for name in ("penalty", "time_penalty"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(
                value, (int, float, np.integer, np.floating)
            ):
                raise ValueError(f"{name} must be a number <= 0, got {value!r}")
            if not math.isfinite(value) or value > 0:
                raise ValueError(f"{name} must be a finite number <= 0, got {value!r}")
        n, p, g = ints["n_agents"], ints["n_prey"], ints["grid_size"]
        if n + p > g**2:
            raise ValueError(
                f"more entities than cells: n_agents + n_prey = {n + p} > grid_size**2 = {g**2}"
            )
        if self.invalid_action not in INVALID_ACTION_MODES:
            raise ValueError(
                f"invalid_action must be one of {INVALID_ACTION_MODES}, got {self.invalid_action!r}"
            )
        plain = {k: int(v) for k, v in ints.items()}
        plain.update(
            penalty=float(self.penalty),
            time_penalty=float(self.time_penalty),
            mask_occupied=bool(self.mask_occupied),
            invalid_action=self.invalid_action,
            state_positions=bool(self.state_positions),
        )
        return HOPPRules(**plain)

    @classmethod
    def of(cls, rules: HOPPRules | None, settings: dict) -> HOPPRules:
        """``rules`` or the keywords ``settings`` (not both), checked."""
        if rules is not None and settings:
            raise ValueError(f"give rules= or keywords, not both (got {sorted(settings)})")
        rules = rules if rules is not None else cls(**settings)  # TypeError names a bad key
        return HOPPRules(**{f.name: getattr(rules, f.name) for f in fields(HOPPRules)}).check()

    def apply(self, env) -> None:
        """Set the rules as attributes of ``env`` (``env.grid_size`` etc.)."""
        env.rules = self
        for f in fields(self):
            setattr(env, f.name, getattr(self, f.name))
        env.agent_state_features = 2 * self.grid_size if self.state_positions else 0
        env.state_dim = 2 * self.grid_size**2 + self.n_agents * env.agent_state_features


def position_features(apos: np.ndarray, grid_size: int, out: np.ndarray) -> None:
    """Write agents' one-hot rows and columns: apos int [..., N, 2] -> out [..., N * 2G]
    (agent i's block: G entries for its row, then G for its column), in place."""
    g = grid_size
    feats = np.zeros((*apos.shape[:-1], 2 * g), dtype=out.dtype)
    np.put_along_axis(feats, apos[..., :1], 1, axis=-1)
    np.put_along_axis(feats, apos[..., 1:] + g, 1, axis=-1)
    out[...] = feats.reshape(out.shape)  # out may be a strided view (the batch's columns)


def validate_placement(options: Mapping, grid_size: int, n_agents: int, n_prey: int):
    """Check ``options["agents"]`` / ``options["prey"]``; return them as lists of (row, col).

    Raises ValueError naming the entity for a wrong count, a malformed or off-grid position,
    or a cell given twice.
    """
    has_agents, has_prey = "agents" in options, "prey" in options
    if has_agents != has_prey:
        missing = "prey" if has_agents else "agents"
        raise ValueError(f"options must give both 'agents' and 'prey'; '{missing}' is missing")
    taken: dict[tuple[int, int], str] = {}
    placed = {}
    for kind, label, count in (("agents", "agent", n_agents), ("prey", "prey", n_prey)):
        positions = list(options[kind])
        if len(positions) != count:
            raise ValueError(
                f"options['{kind}'] has {len(positions)} positions, expected {count} "
                f"(one per {label})"
            )
        cells = []
        for idx, pos in enumerate(positions):
            name = f"{label} {idx}"
            pos = tuple(pos) if isinstance(pos, (list, tuple, np.ndarray)) else (pos,)
            if len(pos) != 2 or not all(_is_int(v) for v in pos):
                raise ValueError(f"{name}: position must be (row, col) integers, got {pos!r}")
            cell = (int(pos[0]), int(pos[1]))
            if not (0 <= cell[0] < grid_size and 0 <= cell[1] < grid_size):
                raise ValueError(f"{name} at {cell} is outside the {grid_size}x{grid_size} grid")
            if cell in taken:
                raise ValueError(f"{name} at {cell} is on a cell already occupied by {taken[cell]}")
            taken[cell] = name
            cells.append(cell)
        placed[kind] = cells
    return placed["agents"], placed["prey"]


class HOPredatorPrey(ParallelEnv):
    """HO-Predator-Prey, PettingZoo parallel API. See the module docstring for the rules.

    Observation per agent: uint8 [2 * (2r+1)**2], an egocentric window with channels
    [agents, prey] (channel-major, row-major inside a channel; the agent itself is in the
    agents channel; off-grid cells 0). ``state()``: uint8 [2 * G * G], the whole grid with the
    same two channels (then who stands where, with ``state_positions``).
    ``infos[agent]["action_mask"]``: uint8 [6], 1 = available.
    """

    metadata = {"render_modes": ["rgb_array"], "name": "hopp_v0", "is_parallelizable": True}

    def __init__(
        self, *, render_mode: str | None = None, rules: HOPPRules | None = None, **settings
    ):
        """``rules`` or its fields as keywords (``HOPredatorPrey(n_agents=4)``)."""
        rules = HOPPRules.of(rules, settings)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        rules.apply(self)
        self.render_mode = render_mode

        self._capture_offsets = ORTHOGONAL + (DIAGONAL if rules.capture_neighbourhood == 8 else ())
        self._catch_offsets = ORTHOGONAL + (DIAGONAL if rules.catch_neighbourhood == 8 else ())
        self._window = 2 * self.obs_radius + 1
        self.obs_dim = 2 * self._window**2

        self.possible_agents = [f"agent_{i}" for i in range(self.n_agents)]
        self.agents: list[str] = []
        self._obs_space = spaces.Box(0, 1, (self.obs_dim,), np.uint8)
        self._act_space = spaces.Discrete(N_ACTIONS)
        self.state_space = spaces.Box(0, 1, (self.state_dim,), np.uint8)

        self._rng = np.random.default_rng()
        self._agent_pos: list[tuple[int, int]] = []
        self._prey_pos: list[tuple[int, int]] = []
        self._prey_alive: list[bool] = []
        self._t = 0

    @classmethod
    def original(cls, **overrides) -> HOPredatorPrey:
        """DCG's original predator-prey: 8 agents, 8 prey, 2 catchers, 4-neighbourhoods."""
        return cls(**{**ORIGINAL_PP, **overrides})

    # -- spaces ------------------------------------------------------------------------
    # The same space objects every call: the PettingZoo API test checks identity.
    def observation_space(self, agent):
        return self._obs_space

    def action_space(self, agent):
        return self._act_space

    # -- views for tests and tools ---------------------------------------------------------
    @property
    def agent_positions(self) -> np.ndarray:
        """int64 [N, 2] (row, col) of every agent (a copy)."""
        return np.array(self._agent_pos, dtype=np.int64).reshape(self.n_agents, 2)

    @property
    def prey_positions(self) -> np.ndarray:
        """int64 [P, 2]; a captured prey keeps its last position (see ``prey_alive``)."""
        return np.array(self._prey_pos, dtype=np.int64).reshape(self.n_prey, 2)

    @property
    def prey_alive(self) -> np.ndarray:
        """bool [P]."""
        return np.array(self._prey_alive, dtype=bool).reshape(self.n_prey)

    @property
    def steps(self) -> int:
        return self._t

    # -- rules ---------------------------------------------------------------------------
    def _inside(self, cell) -> bool:
        return 0 <= cell[0] < self.grid_size and 0 <= cell[1] < self.grid_size

    def _live_prey(self) -> list[tuple[int, int]]:
        return [p for p, alive in zip(self._prey_pos, self._prey_alive) if alive]

    def _blocked(self, cell) -> bool:
        """Off the grid, or holding an agent or a live prey."""
        return not self._inside(cell) or cell in self._agent_pos or cell in self._live_prey()

    def action_masks(self) -> np.ndarray:
        """uint8 [N, 6], 1 = available, for the current positions."""
        masks = np.zeros((self.n_agents, N_ACTIONS), dtype=np.uint8)
        live = self._live_prey()
        for i, (r, c) in enumerate(self._agent_pos):
            for a, (dr, dc) in enumerate(MOVES):
                cell = (r + dr, c + dc)
                # an occupied cell: masked, or (paper's code) available and the move fails
                masks[i, a] = not self._blocked(cell) if self.mask_occupied else self._inside(cell)
            masks[i, STAY] = 1
            masks[i, CATCH] = any((r + dr, c + dc) in live for dr, dc in self._catch_offsets)
        return masks

    def _observe(self, i: int) -> np.ndarray:
        w, rad = self._window, self.obs_radius
        r0, c0 = self._agent_pos[i]
        window = np.zeros((2, w, w), dtype=np.uint8)
        for channel, cells in ((0, self._agent_pos), (1, self._live_prey())):
            for r, c in cells:
                wr, wc = r - r0 + rad, c - c0 + rad
                if 0 <= wr < w and 0 <= wc < w:
                    window[channel, wr, wc] = 1
        return window.reshape(-1)

    def state(self) -> np.ndarray:
        """uint8 [state_dim]: channel 0 agents, channel 1 live prey, each row-major; then,
        with ``state_positions``, each agent's one-hot row and column."""
        g = self.grid_size
        out = np.zeros(self.state_dim, dtype=np.uint8)
        grid = out[: 2 * g * g].reshape(2, g, g)
        for r, c in self._agent_pos:
            grid[0, r, c] = 1
        for r, c in self._live_prey():
            grid[1, r, c] = 1
        if self.state_positions:
            position_features(self.agent_positions, g, out[2 * g * g :])
        return out

    def _outputs(self):
        masks = self.action_masks()
        obs = {a: self._observe(i) for i, a in enumerate(self.possible_agents)}
        infos = {a: {"action_mask": masks[i]} for i, a in enumerate(self.possible_agents)}
        return obs, infos

    def reset(self, seed=None, options=None):
        """Start an episode. ``seed`` reseeds the generator; ``options`` may place entities
        exactly: ``{"agents": [(r, c)] * N, "prey": [(r, c)] * P}`` (then no random draw)."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        options = options or {}
        if "agents" in options or "prey" in options:
            self._agent_pos, self._prey_pos = validate_placement(
                options, self.grid_size, self.n_agents, self.n_prey
            )
        else:
            g = self.grid_size
            cells = self._rng.choice(g * g, size=self.n_agents + self.n_prey, replace=False)
            placed = [(int(cell) // g, int(cell) % g) for cell in cells]
            self._agent_pos = placed[: self.n_agents]
            self._prey_pos = placed[self.n_agents :]
        self._prey_alive = [True] * self.n_prey
        self._t = 0
        self.agents = list(self.possible_agents)
        return self._outputs()

    def _parse_actions(self, actions: Mapping) -> list[int]:
        unknown = set(actions) - set(self.possible_agents)
        if unknown:
            raise ValueError(f"actions for unknown agents: {sorted(unknown)}")
        chosen = []
        masks = self.action_masks()
        for i, agent in enumerate(self.possible_agents):
            if agent not in actions:
                raise ValueError(f"no action given for {agent}")
            a = int(actions[agent])
            if not 0 <= a < N_ACTIONS:
                raise ValueError(f"{agent}: action {a} is not in 0..{N_ACTIONS - 1}")
            if not masks[i, a]:
                if self.invalid_action == "raise":
                    raise ValueError(f"{agent}: action {a} is not available (masked)")
                a = STAY
            chosen.append(a)
        return chosen

    def step(self, actions):
        if not self.agents:
            raise RuntimeError(
                "step() called on a finished episode (or before reset()); call reset() first"
            )
        chosen = self._parse_actions(actions)
        # Both draws every step, whatever happens, so the batch env's streams stay in step.
        keys = self._rng.random(self.n_agents)
        u = self._rng.random(self.n_prey)
        reward = 0.0

        # (1) Captures, all judged on the positions at the start of the step.
        catchers = [pos for pos, a in zip(self._agent_pos, chosen) if a == CATCH]
        captured = []
        for k, (pr, pc) in enumerate(self._prey_pos):
            if not self._prey_alive[k]:
                continue
            count = sum((pr + dr, pc + dc) in catchers for dr, dc in self._capture_offsets)
            if count >= self.n_catchers:
                reward += CAPTURE_REWARD
                captured.append(k)
            elif count >= 1:
                reward += self.penalty
        for k in captured:
            self._prey_alive[k] = False

        # (2) Agents move one at a time; each sees the moves made before it.
        for i in np.argsort(keys, kind="stable"):
            a = chosen[i]
            if a < STAY:
                r, c = self._agent_pos[i]
                target = (r + MOVES[a][0], c + MOVES[a][1])
                if not self._blocked(target):
                    self._agent_pos[i] = target

        # (3) Live prey, in index order, step to a random free orthogonal cell.
        for k in range(self.n_prey):
            if not self._prey_alive[k]:
                continue
            r, c = self._prey_pos[k]
            free = [(r + dr, c + dc) for dr, dc in MOVES if not self._blocked((r + dr, c + dc))]
            if free:
                self._prey_pos[k] = free[int(u[k] * len(free))]

        # (4) Time penalty; then the episode's end.
        reward += self.time_penalty
        self._t += 1
        terminated = not any(self._prey_alive)
        truncated = not terminated and self._t >= self.max_steps

        obs, infos = self._outputs()
        names = self.possible_agents
        rewards = dict.fromkeys(names, reward)
        terminations = dict.fromkeys(names, terminated)
        truncations = dict.fromkeys(names, truncated)
        if terminated or truncated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    # -- rendering -----------------------------------------------------------------------
    def render(self):
        """uint8 [G*20, G*20, 3] when render_mode="rgb_array" (agents blue, prey red)."""
        if self.render_mode is None:
            return None
        g, px = self.grid_size, CELL_PX
        img = np.empty((g * px, g * px, 3), dtype=np.uint8)
        img[:] = _BACKGROUND
        for cells, colour in ((self._agent_pos, _AGENT_RGB), (self._live_prey(), _PREY_RGB)):
            for r, c in cells:
                img[r * px + 3 : (r + 1) * px - 3, c * px + 3 : (c + 1) * px - 3] = colour
        img[::px, :] = _GRID_LINE
        img[:, ::px] = _GRID_LINE
        img[-1, :] = _GRID_LINE
        img[:, -1] = _GRID_LINE
        return img

    def close(self):
        pass
