"""The learner's run loop, shared by local mode and the learner service.

``LearnerLoop`` owns the run's state on disk (checkpoints, ``metrics.jsonl``, the curve),
the ``Learner``, the ``Ingest`` that feeds it, evaluation, and the weights it publishes
(as encoded ``Weights`` bytes, handed to ``publish``). The caller decides where bytes come
from and go to: a local channel or Zenoh.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np

from ddfg import config as C
from ddfg.envs.registry import make_batch_env
from ddfg.records import JsonlLog
from ddfg.rollout import evaluate_policy
from ddfg.spec import EnvSpec
from learner import checkpoint as ckpt
from learner import state as st
from learner.ingest import Ingest
from learner.learner import Learner
from learner.loggers import open_loggers
from learner.metrics import LearnerMetrics
from protocol import encode, make_weights

CHECKPOINT_FORMAT = "ddfg-checkpoint-1"
EVAL_SEED_OFFSET = 1_000_003  # eval envs never share seeds with training envs


def check_checkpoint_config(state: dict, cfg: C.Config, path) -> None:
    if state.get("format") != CHECKPOINT_FORMAT:
        raise ckpt.CheckpointError(
            f"checkpoint {path} has format {state.get('format')!r}, expected {CHECKPOINT_FORMAT!r}"
        )
    diff = [
        k
        for k in C.config_diff(C.with_defaults(state["config"]), cfg.to_dict())
        if k not in C.RESUMABLE_KEYS
    ]
    if diff:
        raise ckpt.CheckpointError(
            f"checkpoint {path} was made with another config: {', '.join(diff)} differ"
        )


class LearnerLoop:
    def __init__(
        self,
        cfg: C.Config,
        spec: EnvSpec,
        *,
        resume: bool,
        publish: Callable[[bytes], None] | None = None,
        metrics: LearnerMetrics | None = None,
        max_pending: int | None = None,
    ):
        self.cfg, self.spec = cfg, spec
        self.run_dir = Path(cfg.run.dir)
        self.publish = publish
        self.metrics = metrics
        self.learner = Learner(cfg, spec)
        self.ckpt_path = self.run_dir / "checkpoints" / "latest.pt"
        self.wall_offset, self.next_eval, self.extra_state = 0.0, 0, {}
        self.damage = st.Damage(metrics)  # damaged state found on loading, by what
        found = ckpt.load_latest(self.ckpt_path, self.damage) if resume else None
        self.resumed_from = found[1] if found is not None else None  # latest.pt or previous
        if found is not None:
            state = found[0]
            check_checkpoint_config(state, cfg, found[1])
            self.learner.load_state_dict(state["learner"])
            self.wall_offset, self.next_eval = float(state["wall_time"]), int(state["next_eval"])
            self.extra_state = dict(state.get("extra", {}))
        # the on-disk Q replay (replay.persist): reloaded, and written from now on
        self.store = st.open_store(
            cfg, self.learner.q_replay, resume=resume, damage=self.damage, metrics=metrics
        )
        self.failed: OSError | None = None  # a write that failed (a full disk) stops the run
        self.ingest = Ingest(self.learner, cfg.run.id, metrics=metrics, max_pending=max_pending)
        self.eval_env = make_batch_env(cfg.env, cfg.eval.episodes, cfg.run.seed + EVAL_SEED_OFFSET)
        self.eval_policy = self.learner.algo.make_policy()
        self.log = JsonlLog(self.run_dir / "metrics.jsonl")
        self.loggers = open_loggers(cfg, self.run_dir)  # TensorBoard: the same lines
        self.t_start = time.perf_counter()
        self.last_ckpt = self.t_start
        self.last_eval: dict = {}
        self._eval_pool: ThreadPoolExecutor | None = None
        self._eval_job: tuple[Future, dict] | None = None  # running: (future, counters)
        self.latest_weights = self._encode_weights()

    # --- time and records ---

    def wall(self) -> float:
        return self.wall_offset + time.perf_counter() - self.t_start

    def snapshot(self) -> dict:
        """Counters, wall time and the last round's losses: the body of a metrics line."""
        lr = self.learner
        rec = {**lr.counters(), "wall_time": round(self.wall(), 3), **lr.last_stats}
        if lr.recent_returns:
            rec["train_return_mean"] = float(np.mean(lr.recent_returns))
        rec["rejected"] = sum(self.ingest.rejected.values())  # same keys in every mode
        if lr.late_switch.start is not None:
            rec["late_start"] = lr.late_switch.start
        return rec

    def record(self, extra: dict | None = None, base: dict | None = None) -> dict:
        """Write a metrics line: ``base`` (default: a snapshot now) plus ``extra``."""
        rec = dict(base) if base is not None else self.snapshot()
        rec.update(extra or {})
        self.log.write(rec)
        for logger in self.loggers:
            logger.write(rec)
        return rec

    # --- the loop's parts ---

    def done(self) -> bool:
        return self.learner.env_steps >= self.cfg.run.total_env_steps

    def train(self) -> int:
        """Update rounds while the update-to-data ratio allows; publish after each."""
        n = 0
        while self.learner.ready():
            self.learner.train_round()
            n += 1
            if self.metrics is not None:
                self.metrics.updates.inc(self.cfg.replay.updates_per_round)
            self.latest_weights = self._encode_weights()
            if self.publish is not None:
                self.publish(self.latest_weights)
        if self.metrics is not None:
            self.metrics.weights_version.set(self.learner.version)
            self.metrics.replay.labels(buffer="q").set(len(self.learner.q_replay))
            gb = self.learner.graph_buffer
            self.metrics.replay.labels(buffer="graph").set(len(gb) if gb is not None else 0)
        return n

    def maybe_eval(self, force: bool = False) -> dict | None:
        """Greedy evaluation every ``eval.every_env_steps``: the record of an evaluation that
        finished since the last call, else None. With ``eval.background`` it runs in a
        thread on a copy of the weights taken when it was due, so training goes on meanwhile;
        its record carries the counters and wall time of that moment. ``force``: evaluate
        now and wait (after any running one)."""
        out = self._collect_eval(wait=force)
        lr = self.learner
        if self._eval_job is not None or (not force and lr.env_steps < self.next_eval):
            return out
        self.eval_policy.load_weights(lr.weights())
        at = self.snapshot()  # the line describes the moment the evaluation was due
        seed = self.cfg.run.seed + lr.rounds
        every = self.cfg.eval.every_env_steps
        self.next_eval = (lr.env_steps // every + 1) * every

        def job() -> dict:
            return evaluate_policy(
                self.eval_env, self.eval_policy, self.cfg.eval.episodes, seed=seed
            )

        if self.cfg.eval.background and not force:
            if self._eval_pool is None:
                self._eval_pool = ThreadPoolExecutor(1, thread_name_prefix="eval")
            self._eval_job = (self._eval_pool.submit(job), at)
            return out
        return self._finish_eval(job(), at)

    def _collect_eval(self, wait: bool) -> dict | None:
        if self._eval_job is None or not (wait or self._eval_job[0].done()):
            return None
        future, at = self._eval_job
        self._eval_job = None
        return self._finish_eval(future.result(), at)

    def _finish_eval(self, res: dict, at: dict) -> dict:
        if self.learner.late_switch.observe(at["env_steps"], res["test_return_mean"]):
            at = {**at, "late_start": self.learner.late_switch.start}
            self.latest_weights = self._encode_weights()  # actors learn of it at once
            if self.publish is not None:
                self.publish(self.latest_weights)
        self.last_eval = self.record(res, base=at)
        if self.metrics is not None:
            self.metrics.test_return.set(res["test_return_mean"])
        return self.last_eval

    def maybe_checkpoint(self, extra: dict | None = None) -> bool:
        if time.perf_counter() - self.last_ckpt < self.cfg.checkpoint.every_s:
            return False
        self.save(extra)
        self.record()
        return True

    def save(self, extra: dict | None = None) -> None:
        if extra is not None:
            self.extra_state = extra
        with_q = self.cfg.checkpoint.keep_q_buffer and self.store is None
        state = {
            "format": CHECKPOINT_FORMAT,
            "config": C.stored_dict(self.cfg),
            "learner": self.learner.state_dict(with_q_buffer=with_q),
            "wall_time": self.wall(),
            "next_eval": self.next_eval,
            "extra": self.extra_state,
        }
        try:
            ckpt.save_atomic(state, self.ckpt_path, previous=ckpt.previous_path(self.ckpt_path))
        except OSError as e:
            if not st.is_write_failure(e):
                raise
            raise self.fail(e, self.ckpt_path) from None
        self.last_ckpt = time.perf_counter()

    def check_writes(self) -> None:
        """Raise the on-disk replay's failed write (a full disk) as the run's last line."""
        if self.store is not None and self.store.error is not None:
            raise self.fail(self.store.error, self.store.writing())

    def fail(self, e: OSError, what=None) -> OSError:
        """Stop on a failed write: ``close`` then keeps the last good checkpoint, writing
        nothing more. Returns the error to raise (``StateWriteError``, one line)."""
        if not isinstance(e, st.StateWriteError):
            what = what or e.filename or f"a file in {self.run_dir}"
            e = st.write_failure(e, what, self.ckpt_path, self.learner.env_steps)
        self.failed = e
        return e

    def close(self, extra: dict | None = None) -> None:
        """Checkpoint, final record, curve: also on Ctrl-C, so a run is always loadable.
        After a failed write (``fail``): only close, the last good checkpoint stays."""
        if self.failed is not None:
            st.close_after_failure(self)
            return
        try:
            try:
                self._collect_eval(wait=True)  # an evaluation still running is recorded
            finally:
                if self._eval_pool is not None:
                    self._eval_pool.shutdown(wait=True)
            if self.store is not None:
                self.store.close()  # what is queued is written
                self.check_writes()
            self.save(extra)
            self.record({"final": True})
        finally:
            self.log.close()
            curve = self.run_dir / "learning_curve.png"
            try:
                from ddfg.analysis.plot import plot_runs

                plot_runs([self.run_dir], curve)
            except Exception as e:  # a plot must never lose a finished run
                print(f"warning: could not plot the learning curve: {e}")
            # a finished run's curve and checkpoint go to the loggers that keep them (W&B)
            finished = self.done()
            for logger in self.loggers:
                try:
                    logger.close(curve if finished else None, self.ckpt_path if finished else None)
                except Exception as e:  # a logger must never lose a finished run either
                    print(f"warning: a logger did not close cleanly: {e}")

    def _encode_weights(self) -> bytes:
        lr = self.learner
        tensors = {k: v.numpy() for k, v in lr.weights().items()}
        return encode(
            make_weights(
                run=self.cfg.run.id,
                sender="learner",
                version=lr.version,
                learner_step=lr.updates,
                env_steps=lr.env_steps,
                tensors=tensors,
                schedule_state=lr.schedule_state,
            )
        )
