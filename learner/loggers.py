"""Where a run's metrics lines go besides ``metrics.jsonl``: TensorBoard event files.

Every numeric value of a metrics line becomes a scalar at step ``env_steps`` under a
grouped tag (``train/loss_q``, ``eval/test_return_mean``, ``graph/graph_entropy``,
``service/rejected``), written with the tensorboard package's own writer. A tag's steps
only rise (TensorBoard reads a step that goes back as a restart and drops what came
after it): a background evaluation's line, written after a later round's, adds its test
values at its own step and leaves out the counters of when it was due, which its tags
already have past that step; a resumed run (restarted from its checkpoint's env steps,
maybe behind lines written before a kill) appends to the same directory only past each
tag's last step there.
"""

from __future__ import annotations

import logging
import numbers
from pathlib import Path

log = logging.getLogger("ddfg.learner")

SKIP = {"env_steps"}  # the step itself
_SERVICE = ("rejected", "pending", "actors_alive", "weights_version", "policy_lag", "queue")
_GRAPH = ("graph_", "factor_order_", "loss_graph", "grad_norm_graph", "loss_v", "grad_norm_v")


def tag(key: str) -> str:
    """The TensorBoard tag of a metrics.jsonl key: its group, then the key as it is."""
    if key.startswith("test_"):
        group = "eval"
    elif key.startswith(_GRAPH):
        group = "graph"
    elif key.startswith(_SERVICE):
        group = "service"
    else:
        group = "train"
    return f"{group}/{key}"


def scalars(record: dict) -> dict[str, float]:
    """The numeric values of a metrics line by tag (booleans and None left out)."""
    return {
        tag(k): float(v)
        for k, v in record.items()
        if k not in SKIP and isinstance(v, numbers.Real) and not isinstance(v, bool)
    }


def last_steps(log_dir: Path) -> dict[str, int]:
    """Each tag's last step in the event files already in ``log_dir`` (a resumed run)."""
    if not any(log_dir.glob("events.out.tfevents.*")):
        return {}
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(log_dir), size_guidance={"scalars": 0})
    acc.Reload()
    return {t: max(e.step for e in acc.Scalars(t)) for t in acc.Tags().get("scalars", [])}


class TensorBoardLog:
    """TensorBoard events for one run: ``write`` a metrics line, ``close`` at the end."""

    def __init__(self, run_dir: str | Path, config_text: str | None = None):
        from torch.utils.tensorboard import SummaryWriter

        self.dir = Path(run_dir) / "tensorboard"
        self.last = last_steps(self.dir)
        fresh = not self.last
        self.writer = SummaryWriter(log_dir=str(self.dir), flush_secs=30)
        if fresh and config_text:
            self.writer.add_text("config", "```yaml\n" + config_text + "\n```", 0)

    def write(self, record: dict) -> None:
        step = record.get("env_steps")
        if not isinstance(step, numbers.Integral):
            return
        for t, v in scalars(record).items():
            if step > self.last.get(t, -1):
                self.writer.add_scalar(t, v, int(step))
                self.last[t] = int(step)

    def close(self) -> None:
        self.writer.close()


def open_loggers(cfg, run_dir: str | Path) -> list:
    """The loggers ``cfg.logging`` turns on (a logger that cannot start says so, once, and
    the run goes on with ``metrics.jsonl``)."""
    out = []
    if cfg.logging.tensorboard:
        try:
            from ddfg import config as C

            out.append(TensorBoardLog(run_dir, C.dump(cfg)))
        except Exception as e:  # e.g. the tensorboard package missing
            log.warning("logging.tensorboard: no TensorBoard events for this run (%s)", e)
    return out
