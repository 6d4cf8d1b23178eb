"""Episodic replay buffers: the Q replay (thousands of episodes) and the graph buffer
(the last few episodes, on-policy, with the graph log-probabilities).

Storage is the episode schema's arrays (``protocol.schema``) with a leading slot axis, the
same names, preallocated and compact so a full buffer's memory is known up front:
observations keep the env's dtype (uint8 for HO-PP's binary windows), masks are uint8,
actions uint8 where A < 256, adjacency bit-packed (N*M bits per step), graph_logp only where
kept. Shapes: C capacity, L episode limit, N agents, O obs dim, S state dim, A actions,
M factors.
"""

from __future__ import annotations

import numpy as np
import torch

from ddfg.algos.batch import Batch
from ddfg.spec import EnvSpec
from protocol.schema import ARRAYS, EpisodeSpec


class EpisodeReplay:
    """Ring buffer of whole episodes; ``sample`` pads a batch to its longest episode."""

    def __init__(
        self,
        capacity: int,
        spec: EnvSpec,
        n_factors: int,
        *,
        store_logp: bool = False,
        reward_normalisation: str | bool | None = None,
        time_limit_terminal: bool = False,
        seed: int = 0,
    ):
        """``reward_normalisation``: None/False (raw rewards), ``"scale"`` (True: divide by
        the std of every reward inserted since the start) or ``"standardise"`` ((r - mean)
        / std over the steps stored now). ``time_limit_terminal``: an episode of the env's
        full length that did not terminate is marked terminal at its last step."""
        C, L, N = capacity, spec.episode_limit, spec.n_agents
        self.capacity, self.spec, self.n_factors = capacity, spec, n_factors
        if reward_normalisation is True:
            reward_normalisation = "scale"
        if reward_normalisation not in (None, False, "scale", "standardise"):
            raise ValueError(
                f"reward_normalisation={reward_normalisation!r}: expected None, "
                "'scale' or 'standardise'"
            )
        self.store_logp, self.reward_normalisation = store_logp, reward_normalisation or None
        self.time_limit_terminal = time_limit_terminal
        self.adj_bytes = (N * n_factors + 7) // 8
        episode = EpisodeSpec.of(spec, n_factors)
        self.data: dict[str, np.ndarray] = {}  # field name -> [C, ...]
        for f in ARRAYS:
            shape, dtype = episode.shape(f, L), episode.dtype(f)
            if f.name == "actions" and spec.n_actions < 256:
                dtype = "uint8"
            elif f.name == "adjacency":
                shape, dtype = (L + 1, self.adj_bytes), "uint8"  # np.packbits per step
            elif f.name == "graph_logp" and not store_logp:
                shape = (0,)
            self.data[f.name] = np.zeros((C, *shape) if shape != (0,) else (0,), dtype=dtype)
        # per slot: env_steps (T), terminated, weights_version, the episode's id (its
        # insertion ordinal in this replay since the run began: 0, 1, 2, ...)
        self.lengths = np.zeros(C, dtype=np.int32)
        self.terminated = np.zeros(C, dtype=bool)
        self.weights_version = np.zeros(C, dtype=np.int64)
        self.ids = np.zeros(C, dtype=np.int64)
        self.on_insert = None  # called with the slot after each insert (the on-disk store)
        self.size, self.pos, self.inserted = 0, 0, 0
        # running reward moments (for normalisation by the std: a scale keeps the optimum)
        self.r_count, self.r_mean, self.r_m2 = 0, 0.0, 0.0
        # per-slot sums of r and r^2 (float64): the moments of what is stored now
        self.r_sum = np.zeros(C, dtype=np.float64)
        self.r_sq = np.zeros(C, dtype=np.float64)
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return self.size

    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.data.values())

    def id_range(self) -> tuple[int, int] | None:
        """(first, last) id of the episodes stored now, oldest and newest; None if empty."""
        if self.size == 0:
            return None
        return int(self.ids[(self.pos - self.size) % self.capacity]), int(
            self.ids[(self.pos - 1) % self.capacity]
        )

    def insert(self, ep) -> int:
        """Store one episode (attributes as ``protocol.messages.Episode``); returns its slot."""
        T = int(ep.actions.shape[0])
        if not 1 <= T <= self.spec.episode_limit:
            raise ValueError(f"episode length {T} outside 1..{self.spec.episode_limit}")
        i, d = self.pos, self.data
        for f in ARRAYS:
            value = getattr(ep, f.name)
            if f.name == "adjacency":
                value = np.packbits(np.asarray(value, dtype=bool).reshape(T + 1, -1), axis=-1)
            elif f.name == "graph_logp" and not self.store_logp:
                continue
            d[f.name][i, : len(value)] = value
        self.lengths[i], self.terminated[i] = T, bool(ep.terminated)
        self.weights_version[i] = int(getattr(ep, "weights_version", 0))
        r64 = np.asarray(ep.rewards, dtype=np.float64)
        self._update_moments(r64)
        self.r_sum[i], self.r_sq[i] = r64.sum(), (r64 * r64).sum()
        self._advance(i)
        if self.on_insert is not None:
            self.on_insert(i)
        return i

    def _advance(self, i: int) -> None:
        self.ids[i] = self.inserted
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        self.inserted += 1

    # --- slots in their storage form (the on-disk store, learner.store) ---

    def slot_fields(self) -> list[tuple[str, int, np.dtype, tuple[int, ...]]]:
        """(name, rows beyond T, dtype, per-row shape) of each stored array, in order: a
        slot's arrays hold ``T + extra`` rows (T+1 for obs ..., T for actions, rewards)."""
        L = self.spec.episode_limit
        return [
            (k, v.shape[1] - L, v.dtype, v.shape[2:]) for k, v in self.data.items() if v.ndim > 1
        ]

    def slot_arrays(self, i: int) -> list[np.ndarray]:
        """Views of slot ``i``'s arrays cut to its length, in ``slot_fields`` order."""
        T = int(self.lengths[i])
        return [self.data[k][i, : T + extra] for k, extra, _, _ in self.slot_fields()]

    def put_stored(
        self, arrays: list[np.ndarray], T: int, terminated: bool, weights_version: int, ep_id: int
    ) -> int:
        """Store an episode given in its storage form (``slot_arrays`` of some slot) under
        id ``ep_id`` (later than every stored one); the running reward moments are left as
        they are (the caller restores them). Returns its slot."""
        i, d = self.pos, self.data
        for (k, _, _, _), a in zip(self.slot_fields(), arrays):
            d[k][i, : len(a)] = a  # (rows beyond: as insert leaves them, masked out)
        self.lengths[i], self.terminated[i] = T, terminated
        self.weights_version[i] = weights_version
        r64 = d["rewards"][i, :T].astype(np.float64)
        self.r_sum[i], self.r_sq[i] = r64.sum(), (r64 * r64).sum()
        self.inserted = ep_id
        self._advance(i)
        return i

    def _update_moments(self, r: np.ndarray) -> None:
        n, mean, m2 = r.size, float(r.mean()), float(((r - r.mean()) ** 2).sum())
        tot = self.r_count + n
        delta = mean - self.r_mean
        self.r_mean += delta * n / tot
        self.r_m2 += m2 + delta**2 * self.r_count * n / tot
        self.r_count = tot

    def reward_scale(self) -> float:
        """The running-std scale (``"scale"``); 1 otherwise."""
        if self.reward_normalisation != "scale" or self.r_count < 2:
            return 1.0
        std = (self.r_m2 / (self.r_count - 1)) ** 0.5
        return 1.0 / std if std > 1e-6 else 1.0

    def stored_moments(self) -> tuple[float, float]:
        """(mean, std) of the rewards of the valid steps stored now (std 1 if degenerate)."""
        n = int(self.lengths[: self.size].sum())
        if n < 2:
            return 0.0, 1.0
        mean = float(self.r_sum[: self.size].sum()) / n
        var = max(0.0, float(self.r_sq[: self.size].sum()) / n - mean * mean)
        std = var**0.5
        return mean, (std if std > 1e-6 else 1.0)

    def _rewards(self, idx: np.ndarray, T: int) -> np.ndarray:
        r = self.data["rewards"][idx, :T]
        if self.reward_normalisation == "standardise":
            mean, std = self.stored_moments()
            return ((r - np.float32(mean)) / np.float32(std)).astype(np.float32)
        return r * np.float32(self.reward_scale())

    def sample(self, n: int) -> Batch:
        """n episodes uniformly (with replacement only if fewer are stored)."""
        idx = self.rng.choice(self.size, size=n, replace=self.size < n)
        return self.batch(idx)

    def latest(self, n: int | None = None) -> Batch:
        """The most recent n episodes (all stored when n is None)."""
        n = self.size if n is None else min(n, self.size)
        idx = (self.pos - 1 - np.arange(n)) % self.capacity
        return self.batch(idx[::-1].copy())

    def batch(self, idx: np.ndarray) -> Batch:
        """The episodes ``idx`` as a ``Batch``, padded to the longest (graph_logp where
        kept)."""
        if len(idx) == 0:
            raise ValueError("empty batch: the buffer holds no episodes yet")
        N, M = self.spec.n_agents, self.n_factors
        lens = self.lengths[idx]
        T = int(lens.max())
        steps = np.arange(T)
        mask = steps[None, :] < lens[:, None]
        last = steps[None, :] == (lens[:, None] - 1)
        d = self.data
        avail = d["avail"][idx, : T + 1].astype(bool)
        # padding steps (after the final observation) get every action available, so
        # max-plus sees a well-formed graph; their results are masked out of every loss.
        pad = np.arange(T + 1)[None, :] > lens[:, None]
        avail[pad] = True
        term = self.terminated[idx]
        if self.time_limit_terminal:
            term = term | (lens >= self.spec.episode_limit)
        bits = np.unpackbits(d["adjacency"][idx, : T + 1], axis=-1, count=N * M)
        logp = torch.from_numpy(d["graph_logp"][idx, : T + 1]) if self.store_logp else None
        return Batch(
            obs=torch.from_numpy(d["obs"][idx, : T + 1]),
            state=torch.from_numpy(d["state"][idx, : T + 1]),
            avail=torch.from_numpy(avail),
            alive=torch.from_numpy(d["alive"][idx, : T + 1].astype(bool)),
            actions=torch.from_numpy(d["actions"][idx, :T].astype(np.int64)),
            # padding steps are masked out of every loss: their (shifted) values do not count
            rewards=torch.from_numpy(self._rewards(idx, T)),
            terminated=torch.from_numpy(last & term[:, None]),
            mask=torch.from_numpy(mask),
            adjacency=torch.from_numpy(bits.reshape(len(idx), T + 1, N, M).astype(bool)),
            lengths=torch.from_numpy(lens.astype(np.int64)),
            graph_logp=logp,
        )

    # --- checkpointing (plain tensors and numbers only: loads with weights_only=True) ---

    _PER_SLOT = ("lengths", "terminated", "weights_version", "r_sum", "r_sq", "ids")
    # checkpoints from before the replay took the schema's names
    _OLD_NAMES = {"adj": "adjacency", "logp": "graph_logp", "version": "weights_version"}

    def _stored(self) -> dict[str, np.ndarray]:
        """name -> [C, ...] of everything a checkpoint keeps (graph_logp where kept)."""
        out = {k: v for k, v in self.data.items() if v.ndim > 1}
        out.update((k, getattr(self, k)) for k in self._PER_SLOT)
        return out

    def state_dict(self) -> dict:
        n = self.size
        order = (self.pos - n + np.arange(n)) % self.capacity  # oldest first
        out = {
            k: torch.from_numpy(np.ascontiguousarray(v[order])) for k, v in self._stored().items()
        }
        out.update(
            size=n, inserted=self.inserted, r_count=self.r_count, r_mean=self.r_mean, r_m2=self.r_m2
        )
        return out

    def load_state_dict(self, s: dict) -> None:
        n = min(int(s["size"]), self.capacity)
        s = {self._OLD_NAMES.get(k, k): v for k, v in s.items()}
        for k, dst in self._stored().items():
            if k in s:
                src = s[k].numpy()
                dst[:n] = src[len(src) - n :]
        self.size, self.pos = n, n % self.capacity
        if "r_sum" not in s:  # a checkpoint from before the per-slot sums
            rewards = self.data["rewards"]
            valid = np.arange(rewards.shape[1])[None, :] < self.lengths[:n, None]
            r = np.where(valid, rewards[:n].astype(np.float64), 0.0)
            self.r_sum[:n], self.r_sq[:n] = r.sum(1), (r * r).sum(1)
        self.inserted = int(s["inserted"])
        if "ids" not in s:  # a checkpoint from before the ids: the last n of those inserted
            self.ids[:n] = self.inserted - n + np.arange(n)
        self.r_count = int(s["r_count"])
        self.r_mean, self.r_m2 = float(s["r_mean"]), float(s["r_m2"])
