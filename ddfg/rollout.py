"""The actor: B batched envs, an inference-only policy, epsilon-greedy exploration, and
per-env episode recording (observations, actions, rewards, sampled adjacency matrices and
their log-probabilities, the weight version that acted).

It never names an algorithm: it calls ``Policy.act`` and hands finished episodes to a sink.
The same class runs in local mode, in actor processes, on Ray and in evaluation.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

import numpy as np
import torch

from ddfg import schedule
from ddfg.algos.base import Policy
from ddfg.envs.registry import make_batch_env
from ddfg.schedule import as_schedule, linear
from protocol.schema import ARRAYS, EpisodeRecord, EpisodeSpec

if TYPE_CHECKING:
    from ddfg import config as C


def linear_epsilon(start: float, finish: float, anneal_steps: int) -> Callable[[int], float]:
    """Epsilon by global env steps, linear from start to finish over anneal_steps."""
    return linear(start, finish, anneal_steps)


class ActorWorker:
    """Steps a batch env with a policy; ``step()`` returns the episodes that just ended."""

    def __init__(
        self,
        env,
        policy: Policy,
        *,
        actor_id: int = 0,
        incarnation: int = 0,
        seed: int = 0,
        epsilon: Callable[[int], float] | float = 0.0,
        greedy_graph: bool = False,
        stagger: bool = False,
        explore_bias: Callable[[int], float] | float = 0.0,
        explore_bias_prob: float = 1.0,
        schedules: Callable[[int, Mapping[str, float]], Mapping[str, float]] | None = None,
    ):
        """``stagger``: env i's first episode is cut (time-limit truncation, bootstrapped by
        the learner like any other) after ``limit * (i + 1) // B`` steps, so that the B
        envs end their episodes spread over time, not all in the same step: the learner
        then gets a steady stream and trains on fresher episodes (lower policy lag).
        ``explore_bias``: ``algo.explore_bias_std``, or its schedule by global env steps;
        each env's z [A] is drawn at each of its episode starts (0 at step 0: no draws, the
        streams as without it); ``explore_bias_prob``: the chance that an episode's z is
        drawn at all (else 0). ``schedules``: the acting schedules, (the learner's env
        steps, the schedule state of the last weights) -> ``{"epsilon", "explore_bias"}``
        (``ddfg.schedule.acting_values`` for the run's settings, as ``make_actor`` passes
        it); given, it replaces ``epsilon`` and ``explore_bias``."""
        self.env, self.policy = env, policy
        self.actor_id, self.incarnation, self.seed = actor_id, incarnation, seed
        if schedules is None:
            eps_at, bias_at = as_schedule(epsilon), as_schedule(explore_bias)

            def schedules(steps, _state):
                return {"epsilon": eps_at(steps), "explore_bias": bias_at(steps)}

        self.schedules = schedules
        self.schedule_state: dict[str, float] = {}  # the last weights' (none yet)
        self.greedy_graph = greedy_graph
        # annealed to 0 later: z still drawn
        self.bias_on = self.schedules(0, {})["explore_bias"] > 0
        self.explore_bias_prob = float(explore_bias_prob)
        self.gen = torch.Generator().manual_seed(seed)
        # z has its own stream: the bias, on or annealed off, leaves the others' draws alone
        self.bias_gen = torch.Generator().manual_seed(seed + 7_919)
        B, N, L = env.n_envs, env.n_agents, env.episode_limit
        M = policy.adjacency_columns(greedy_graph)
        self.B, self.N, self.M = B, N, M
        self.weights_version = 0
        self.global_env_steps = 0  # the learner's count (sets epsilon); local count otherwise
        self.env_steps = 0  # steps taken by this actor
        self.episodes = 0
        self.seq = 0
        # per-env episode under construction, preallocated for the longest episode: the
        # episode schema's arrays with a leading env axis
        self.spec = EpisodeSpec(
            N, env.n_actions, env.obs_dim, env.state_dim, M, env.obs_dtype, env.state_dtype, L
        )
        self.buf = self.spec.allocate((B,))
        self.t = np.zeros(B, dtype=np.int64)
        self.limit = L
        self.cap = np.full(B, L, dtype=np.int64)  # steps after which an episode is cut
        if stagger and B > 1:
            self.cap = np.maximum(1, (L * (np.arange(B) + 1)) // B)
        self._reset_all()

    def _reset_all(self) -> None:
        self.obs, self.state, self.avail = (np.array(x) for x in self.env.reset())
        self.alive = np.asarray(self.env.alive(), dtype=bool).copy()
        self.hidden = self.policy.initial_state(self.B)
        self.prev = torch.full((self.B, self.N), -1, dtype=torch.long)
        self.t[:] = 0
        self.bias_z = self._draw_bias(self.B)

    def _draw_bias(self, n: int) -> torch.Tensor | None:
        """z [n, A] ~ N(0, 1) for n episode starts, or None when the bias is off."""
        if not self.bias_on:
            return None
        z = torch.randn(n, self.env.n_actions, generator=self.bias_gen)
        if self.explore_bias_prob < 1:
            z *= (torch.rand(n, 1, generator=self.bias_gen) < self.explore_bias_prob).float()
        return z

    def set_weights(
        self,
        tensors: dict,
        version: int,
        global_env_steps: int | None = None,
        schedule_state: Mapping[str, float] | None = None,
    ):
        """Apply published weights (between steps); ``schedule_state``: the run's schedule
        state published with them (``Weights.schedule_state``; None: none), which the
        acting schedules read from now on."""
        self.policy.load_weights(tensors)
        self.weights_version = int(version)
        if global_env_steps is not None:
            self.global_env_steps = int(global_env_steps)
        self.schedule_state = dict(schedule_state or {})

    def acting_values(self) -> Mapping[str, float]:
        """The acting schedules now: at the learner's env steps (as this actor counts them
        on from the last weights) and the last weights' schedule state."""
        return self.schedules(self.global_env_steps, self.schedule_state)

    def bias_scale(self) -> float:
        """explore_bias's scale now (``acting_values``)."""
        return self.acting_values()["explore_bias"]

    def _record_obs(self, envs: np.ndarray, **step: np.ndarray) -> None:
        """Store step t of the envs ``envs``: the arrays of the (T+1)-long fields."""
        t = self.t[envs]
        for name, value in step.items():
            self.buf[name][envs, t] = value[envs]

    def step(self) -> list[EpisodeRecord]:
        """One step of every env; returns the episodes that ended in it."""
        values = self.acting_values()
        eps = values["epsilon"]
        scale = 0.0 if self.bias_z is None else values["explore_bias"]
        bias = {"action_bias": scale * self.bias_z} if scale > 0 else {}
        out = self.policy.act(
            self.obs,
            self.state,
            self.avail,
            self.alive,
            self.prev,
            self.hidden,
            epsilon=eps,
            greedy_graph=self.greedy_graph,
            generator=self.gen,
            **bias,
        )
        actions = out.actions.numpy()
        all_envs = np.arange(self.B)
        self._record_obs(
            all_envs,
            obs=self.obs,
            state=self.state,
            avail=self.avail,
            alive=self.alive,
            adjacency=out.adjacency.numpy(),
            graph_logp=out.logp.numpy(),
        )
        obs, state, avail, reward, term, trunc = self.env.step(actions)
        self.buf["actions"][all_envs, self.t] = actions
        self.buf["rewards"][all_envs, self.t] = reward
        self.t += 1
        self.env_steps += self.B
        self.global_env_steps += self.B
        self.hidden, self.prev = out.hidden, out.actions.clone()
        # batch envs return views of their buffers: keep copies
        self.obs, self.state, self.avail = obs.copy(), state.copy(), avail.copy()
        self.alive = np.array(self.env.alive(), dtype=bool)
        trunc = trunc | ((self.t >= self.cap) & ~term)  # a staggered first episode ends
        done = np.flatnonzero(term | trunc)
        if done.size == 0:
            return []
        self.cap[done] = self.limit
        # The final observation's graph is stored too: the Q target bootstraps through a
        # time-limit truncation with the next-step graph.
        d = torch.from_numpy(done)
        fin = self.policy.act(
            obs[done],
            state[done],
            avail[done],
            self.alive[done],
            self.prev[d],
            self.hidden[d],
            epsilon=0.0,
            greedy_graph=self.greedy_graph,
            generator=self.gen,
        )
        adj_full = np.zeros((self.B, self.N, self.M), dtype=bool)
        logp_full = np.zeros((self.B, self.M), dtype=np.float32)
        adj_full[done], logp_full[done] = fin.adjacency.numpy(), fin.logp.numpy()
        self._record_obs(
            done,
            obs=obs,
            state=state,
            avail=avail,
            alive=self.alive,
            adjacency=adj_full,
            graph_logp=logp_full,
        )
        episodes = [self._finish(int(i), bool(term[i])) for i in done]
        mask = np.zeros(self.B, dtype=bool)
        mask[done] = True
        r_obs, r_state, r_avail = self.env.reset(mask)
        self.obs, self.state, self.avail = (np.array(x) for x in (r_obs, r_state, r_avail))
        self.alive = np.asarray(self.env.alive(), dtype=bool).copy()
        self.hidden = self.hidden.clone()
        self.hidden[d] = self.policy.initial_state(len(done))
        self.prev[d] = -1
        self.t[done] = 0
        if self.bias_z is not None:
            self.bias_z[d] = self._draw_bias(len(done))
        return episodes

    def _finish(self, i: int, terminated: bool) -> EpisodeRecord:
        T = int(self.t[i])
        arrays = {f.name: self.buf[f.name][i, : self.spec.shape(f, T)[0]].copy() for f in ARRAYS}
        self.seq += 1
        self.episodes += 1
        return EpisodeRecord(
            **arrays,
            terminated=terminated,
            episode_return=float(arrays["rewards"].sum()),
            env_steps=T,
            weights_version=self.weights_version,
            actor_id=self.actor_id,
            incarnation=self.incarnation,
            seq=self.seq,
            seed=self.seed,
        )


def evaluate_policy(
    env,
    policy: Policy,
    n_episodes: int,
    *,
    seed: int = 0,
    greedy_graph: bool = True,
    per_episode: bool = False,
) -> dict:
    """Greedy evaluation: epsilon 0, the most probable graph; the first episode of each env.
    ``per_episode``: also ``test_returns``, each env's return in env order (two policies on
    envs of the same seed play the same start states: a paired comparison)."""
    if env.n_envs < n_episodes:
        raise ValueError(f"eval env has {env.n_envs} envs, need {n_episodes}")
    worker = ActorWorker(env, policy, seed=seed, epsilon=0.0, greedy_graph=greedy_graph)
    graphs = GraphStats(env, worker.M)
    returns: dict[int, float] = {}
    lengths: dict[int, int] = {}
    metrics: dict[int, dict[str, float]] = {}  # env-reported, e.g. SMAC/SMAX battle_won
    order = []
    while len(returns) < n_episodes:
        counting = np.array([i not in returns for i in range(worker.B)])
        positions = graphs.positions()
        t_before = worker.t.copy()
        tagged = _tagged(worker)
        graphs.add(worker.buf["adjacency"][np.arange(worker.B), t_before], positions, counting)
        for ep in tagged:
            env_i, rec = ep
            if env_i not in returns:
                returns[env_i], lengths[env_i] = rec.episode_return, rec.env_steps
                # (kept by the env for its last finished episode, through the reset)
                metrics[env_i] = {
                    k: float(v[env_i])
                    for k, v in (getattr(env, "episode_metrics", None) or {}).items()
                }
                order.append(env_i)
    first = order[:n_episodes]
    vals = np.array([returns[i] for i in first])
    lens = np.array([lengths[i] for i in first])
    out = {
        "test_return_mean": float(vals.mean()),
        "test_return_std": float(vals.std()),
        "test_length_mean": float(lens.mean()),
    }
    out.update(graphs.summary())
    if per_episode:
        out["test_returns"] = [float(returns[i]) for i in sorted(first)]
    for k in sorted({k for i in first for k in metrics[i]}):
        v = np.array([metrics[i].get(k, np.nan) for i in first], dtype=float)
        if np.isfinite(v).any():
            out[f"test_{k}_mean"] = float(np.nanmean(v))  # battle_won: the win rate
    return out


class GraphStats:
    """What the evaluation's graphs look like: the share of factors of each order (1 ..
    4) and, on grid envs (``env.agent_positions``), the mean Chebyshev distance in cells
    between the agents of a factor of order >= 2 (mean over its pairs)."""

    def __init__(self, env, n_factors: int):
        self.env, self.M = env, n_factors
        self.orders = np.zeros(5, dtype=np.int64)
        self.dist_sum, self.dist_n = 0.0, 0

    def positions(self) -> np.ndarray | None:
        pos = getattr(self.env, "agent_positions", None)
        return None if pos is None else np.asarray(pos)

    def add(self, adjacency: np.ndarray, positions: np.ndarray | None, rows: np.ndarray):
        """adjacency bool [B, N, M] of one step, positions int [B, N, 2] (or None), rows
        bool [B]: the envs that count."""
        if self.M == 0 or not rows.any():
            return
        adj = adjacency[rows]
        order = adj.sum(1)  # [b, M]
        self.orders += np.bincount(order.ravel(), minlength=5)[:5]
        if positions is None:
            return
        pos = positions[rows]  # [b, N, 2]
        cheb = np.abs(pos[:, :, None, :] - pos[:, None, :, :]).max(-1)  # [b, N, N]
        pair = adj[:, :, None, :] & adj[:, None, :, :]  # [b, N, N, M]: i, j both in j's
        pair_sum = (cheb[..., None] * pair).sum((1, 2)) / 2  # [b, M]
        n_pairs = order * (order - 1) / 2
        ok = n_pairs > 0
        self.dist_sum += float((pair_sum[ok] / n_pairs[ok]).sum())
        self.dist_n += int(ok.sum())

    def summary(self) -> dict[str, float]:
        total = int(self.orders[1:].sum())
        if total == 0:
            return {}
        out = {
            f"test_factor_order_{d}": float(self.orders[d] / total)
            for d in range(1, 5)
            if self.orders[d] or d <= 3
        }
        if self.dist_n:
            out["test_factor_distance"] = self.dist_sum / self.dist_n
        return out


def _tagged(worker: ActorWorker):
    """Step once and yield (env index, episode) for the episodes that ended."""
    before = worker.t.copy()
    eps = worker.step()
    ended = np.flatnonzero(worker.t < before + 1)
    return list(zip(ended.tolist(), eps))


def make_actor(cfg: C.Config, policy, *, actor_id: int, incarnation: int) -> ActorWorker:
    """An actor's worker: its own env seeds (per actor and incarnation); its epsilon and
    action bias are ``ddfg.schedule.acting_values`` of the run's settings."""
    a = cfg.algo
    seed = cfg.run.seed + 10_000 * (actor_id + 1) + 101 * incarnation
    return ActorWorker(
        make_batch_env(cfg.env, cfg.run.envs_per_actor, seed),
        policy,
        actor_id=actor_id,
        incarnation=incarnation,
        seed=seed,
        stagger=cfg.run.stagger_episodes,
        explore_bias_prob=a.explore_bias_prob,
        schedules=functools.partial(schedule.acting_values, a),
    )
