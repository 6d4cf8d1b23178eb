"""The learner's core: replay buffers, the update schedule, weights and checkpoint state.

It knows no transport: episodes come in through ``insert`` and weights go out through
``weights()``, so local mode, the Zenoh service and tests drive the same object.
The schedule is the paper's update-to-data ratio: after every ``update_every_episodes`` new
episodes, ``updates_per_round`` gradient steps on ``batch_episodes`` sampled episodes, then
the graph policy's PPO epochs on the graph buffer.
"""

from __future__ import annotations

import collections
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

from ddfg import schedule
from ddfg.algos import build
from ddfg.schedule import LateSwitch
from ddfg.spec import EnvSpec
from learner.replay import EpisodeReplay


class Learner:
    def __init__(self, cfg, spec: EnvSpec):
        self.cfg, self.spec = cfg, spec
        torch.manual_seed(cfg.run.seed)
        self.device = learner_device(cfg.learner.device)
        self.algo = build(cfg, spec).to(self.device)
        M = self.algo.n_factors
        rp = cfg.replay
        a = cfg.algo
        norm = (
            None
            if not a.reward_normalisation
            else "standardise"
            if a.reward_norm_mode == "replay_standardise"
            else "scale"
        )
        self.q_replay = EpisodeReplay(
            rp.q_episodes,
            spec,
            M,
            seed=cfg.run.seed,
            reward_normalisation=norm,
            time_limit_terminal=a.time_limit_terminal,
        )
        self.graph_buffer = None
        if self.algo.uses_graph_buffer:
            self.graph_buffer = EpisodeReplay(
                rp.graph_episodes,
                spec,
                M,
                store_logp=True,
                time_limit_terminal=a.time_limit_terminal,
            )
        self.env_steps = 0
        self.episodes = 0
        self.updates = 0  # gradient steps
        self.rounds = 0
        self.version = 0  # weights version, +1 per update round
        self.pending = 0  # episodes not yet paid for by an update round
        self.train_time = 0.0
        self.last_stats: dict[str, float] = {}
        self.recent_returns: list[float] = []
        # per recent episode: the share of its sampled factors of each order 1..Dmax
        self.recent_orders: collections.deque[np.ndarray] = collections.deque(maxlen=32)
        self._pool: ThreadPoolExecutor | None = None  # for concurrent graph updates
        self.late_switch = LateSwitch(
            a.late_switch_return, a.late_switch_evals, a.explore_bias_anneal_start
        )

    @property
    def schedule_state(self) -> dict[str, float]:
        """The run's schedule state (``ddfg.schedule``): what the schedules read besides
        the settings and the env steps; published with the weights."""
        return self.late_switch.state

    # --- data in ---

    def insert(self, ep) -> None:
        """Add one validated episode to both buffers."""
        self.q_replay.insert(ep)
        if self.graph_buffer is not None:
            self.graph_buffer.insert(ep)
        self.env_steps += int(ep.actions.shape[0])
        self.episodes += 1
        # warm-up episodes (the paper's code: the first 32) fill the replay but are owed no
        # updates: the first round comes update_every_episodes after them
        if self.episodes > self.cfg.replay.warmup_episodes:
            self.pending += 1
        self.recent_returns = (self.recent_returns + [float(ep.episode_return)])[-100:]
        if self.algo.n_factors > 0:
            adj = np.asarray(ep.adjacency, dtype=bool)[:-1]  # [T, N, M], acted-on steps
            orders = adj.sum(axis=1).ravel()
            self.recent_orders.append(
                np.bincount(orders, minlength=adj.shape[1] + 1) / max(1, orders.size)
            )
        self.algo.on_episodes(self.episodes)

    def ready(self) -> bool:
        rp = self.cfg.replay
        return self.pending >= rp.update_every_episodes and len(self.q_replay) >= rp.batch_episodes

    # --- training ---

    def train_round(self) -> dict[str, float]:
        """One round: the Q/V gradient steps, then the graph policy's PPO update."""
        rp = self.cfg.replay
        t0 = time.perf_counter()
        stats: dict[str, list[float]] = {}
        job = running = None
        values = schedule.learner_values(self.cfg.algo, self.env_steps, self.schedule_state)
        if (
            self.graph_buffer is not None
            and len(self.graph_buffer) > 0
            and self.algo.graph_active(self.env_steps)
        ):
            job = self.algo.graph_job(self.graph_buffer.latest().to(self.device))
            if self.algo.concurrent_graph_job:
                # the job reads a snapshot: run it on the second core beside the Q steps
                # (torch ops and the max-plus kernel release the GIL)
                if self._pool is None:
                    self._pool = ThreadPoolExecutor(1, thread_name_prefix="graph-update")
                running = self._pool.submit(job)
        for _ in range(rp.updates_per_round):
            batch = self.q_replay.sample(rp.batch_episodes).to(self.device)
            for k, v in self.algo.update(batch, values).items():
                stats.setdefault(k, []).append(v)
            self.updates += 1
        if job is not None:
            for k, v in (running.result() if running is not None else job()).items():
                stats.setdefault(k, []).append(v)
        self.pending -= rp.update_every_episodes
        self.rounds += 1
        self.version += 1
        self.train_time += time.perf_counter() - t0
        self.last_stats = {k: float(np.mean(v)) for k, v in stats.items()}
        self.last_stats.update(self.order_shares())
        if getattr(self.q_replay, "reward_normalisation", None) == "scale":
            # the running scale drifts as the policy changes; Q learnt at an older scale lags
            self.last_stats["reward_scale"] = self.q_replay.reward_scale()
        return self.last_stats

    def order_shares(self) -> dict[str, float]:
        """``factor_order_d``: the share of sampled factors of order d (1..3 at most shown)
        over the latest episodes' steps; empty for algorithms without sampled factors."""
        if not self.recent_orders:
            return {}
        n = min(len(x) for x in self.recent_orders)
        mean = np.mean([x[:n] for x in self.recent_orders], axis=0)
        return {f"factor_order_{d}": float(mean[d]) for d in range(1, min(n, 4))}

    def weights(self) -> dict[str, torch.Tensor]:
        return self.algo.weights()

    def counters(self) -> dict[str, int]:
        return {
            "env_steps": self.env_steps,
            "episodes": self.episodes,
            "updates": self.updates,
            "rounds": self.rounds,
            "version": self.version,
            "pending": self.pending,
        }

    # --- checkpoint state (tensors and plain numbers: weights_only-loadable) ---

    def state_dict(self, *, with_q_buffer: bool) -> dict:
        out = {
            "algo": self.algo.state_dict(),
            "counters": self.counters(),
            "train_time": self.train_time,
            "torch_rng": torch.get_rng_state(),
            "replay_rng": _rng_state(self.q_replay.rng),
            "late_switch": self.late_switch.state_dict(),
        }
        if self.graph_buffer is not None:
            out["graph_buffer"] = self.graph_buffer.state_dict()
        if with_q_buffer:
            out["q_buffer"] = self.q_replay.state_dict()
        return out

    def load_state_dict(self, s: dict) -> None:
        self.algo.load_state_dict(s["algo"])
        c = s["counters"]
        self.env_steps, self.episodes, self.updates = c["env_steps"], c["episodes"], c["updates"]
        self.rounds, self.version, self.pending = c["rounds"], c["version"], c["pending"]
        self.train_time = float(s["train_time"])
        torch.set_rng_state(s["torch_rng"])
        _set_rng_state(self.q_replay.rng, s["replay_rng"])
        if self.graph_buffer is not None and "graph_buffer" in s:
            self.graph_buffer.load_state_dict(s["graph_buffer"])
        if "q_buffer" in s:
            self.q_replay.load_state_dict(s["q_buffer"])
        if "late_switch" in s:  # checkpoints from before the switch have none
            self.late_switch.load_state_dict(s["late_switch"])


def learner_device(name: str) -> torch.device:
    """``learner.device`` as a torch device; ValueError naming the key where this machine
    has no such device (the learner process says so in one line and exits)."""
    device = torch.device(name)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"learner.device={name}: torch sees no CUDA device here "
                f"(torch {torch.__version__}, CUDA build: {torch.version.cuda or 'none'})"
            )
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(
                f"learner.device={name}: this machine has {torch.cuda.device_count()} "
                "CUDA device(s)"
            )
    return device


def _rng_state(rng: np.random.Generator) -> dict:
    st = rng.bit_generator.state
    # 128-bit PCG64 words as strings: plain, and loadable with weights_only=True
    return {
        "state": str(st["state"]["state"]),
        "inc": str(st["state"]["inc"]),
        "has_uint32": int(st["has_uint32"]),
        "uinteger": int(st["uinteger"]),
    }


def _set_rng_state(rng: np.random.Generator, s: dict) -> None:
    st = rng.bit_generator.state
    st["state"] = {"state": int(s["state"]), "inc": int(s["inc"])}
    st["has_uint32"], st["uinteger"] = int(s["has_uint32"]), int(s["uinteger"])
    rng.bit_generator.state = st
