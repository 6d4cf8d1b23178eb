"""Where a run's metrics lines go besides ``metrics.jsonl``: TensorBoard event files and
a Weights & Biases run.

Every numeric value of a metrics line becomes a scalar at step ``env_steps`` under a
grouped tag (``train/loss_q``, ``eval/test_return_mean``, ``graph/graph_entropy``,
``service/rejected``), written with the tensorboard package's own writer. A tag's steps
only rise (TensorBoard reads a step that goes back as a restart and drops what came
after it): a background evaluation's line, written after a later round's, adds its test
values at its own step and leaves out the counters of when it was due, which its tags
already have past that step; a resumed run (restarted from its checkpoint's env steps,
maybe behind lines written before a kill) appends to the same directory only past each
tag's last step there.

W&B gets the same tags and values with ``env_steps`` as their x axis, the run's config,
and at the end of a finished run the learning curve and the final checkpoint (an
artifact). The W&B run's id and each tag's last step are kept in
``<run.dir>/wandb/ddfg-run.json``: a resumed run resumes the same W&B run and, as for
TensorBoard, logs only past each tag's last step.
"""

from __future__ import annotations

import json
import logging
import numbers
import os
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

    def close(self, curve: Path | None = None, checkpoint: Path | None = None) -> None:
        self.writer.close()


def wandb_has_key() -> bool:
    """Whether W&B would find an API key here (the environment or a netrc entry)."""
    if os.environ.get("WANDB_API_KEY"):
        return True
    try:  # wandb's own netrc lookup, for the host it is set to
        import wandb
        from wandb.sdk.lib.wbauth.wbnetrc import read_netrc_auth

        return bool(read_netrc_auth(host=wandb.Settings().base_url))
    except Exception:
        return False


def wandb_mode(setting: str) -> str:
    """``logging.wandb_mode``: auto is online where a key is set, else offline."""
    if setting == "auto":
        return "online" if wandb_has_key() else "offline"
    return setting


def new_run_id() -> str:
    """A fresh W&B run id (8 lowercase letters and digits, as wandb makes them)."""
    import secrets
    import string

    return "".join(secrets.choice(string.ascii_lowercase + string.digits) for _ in range(8))


class WandbLog:
    """One W&B run for one ddfg run: ``write`` a metrics line; ``close`` logs the learning
    curve and the checkpoint of a finished run, then finishes the W&B run."""

    STATE = "ddfg-run.json"

    def __init__(self, cfg, run_dir: str | Path, config: dict):
        import wandb

        self.run_dir = Path(run_dir)
        self.state_path = self.run_dir / "wandb" / self.STATE
        self.state_path.parent.mkdir(parents=True, exist_ok=True)
        state = json.loads(self.state_path.read_text()) if self.state_path.exists() else {}
        self.last: dict[str, int] = {k: int(v) for k, v in state.get("last", {}).items()}
        lg = cfg.logging
        self.run = wandb.init(
            project=lg.wandb_project,
            entity=lg.wandb_entity,
            mode=wandb_mode(lg.wandb_mode),
            dir=str(self.run_dir),
            id=state.get("id") or new_run_id(),
            resume="allow",
            name=cfg.run.id,
            config=config,
            settings=wandb.Settings(console="off", quiet=True, x_disable_stats=True),
        )
        self.run.define_metric("env_steps")
        self.run.define_metric("*", step_metric="env_steps")
        self.id = self.run.id
        self._save()

    def _save(self) -> None:
        tmp = self.state_path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"id": self.id, "last": self.last}))
        os.replace(tmp, self.state_path)

    def write(self, record: dict) -> None:
        step = record.get("env_steps")
        if not isinstance(step, numbers.Integral):
            return
        new = {t: v for t, v in scalars(record).items() if step > self.last.get(t, -1)}
        if not new:
            return
        self.run.log({**new, "env_steps": int(step)})
        self.last.update(dict.fromkeys(new, int(step)))
        self._save()

    def close(self, curve: Path | None = None, checkpoint: Path | None = None) -> None:
        import wandb

        try:
            if curve is not None and curve.exists():
                self.run.log({"eval/learning_curve": wandb.Image(str(curve))})
            if checkpoint is not None and checkpoint.exists():
                art = wandb.Artifact(f"{self.id}-model", type="model")
                art.add_file(str(checkpoint), name="latest.pt")
                self.run.log_artifact(art)
        finally:
            self.run.finish()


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
    if cfg.logging.wandb:
        try:
            from ddfg import config as C

            out.append(WandbLog(cfg, run_dir, C.stored_dict(cfg)))
        except ImportError as e:
            log.warning("logging.wandb: no W&B run (%s; pip install 'ddfg[wandb]')", e)
        except Exception as e:  # e.g. online with no way to its server
            log.warning("logging.wandb: no W&B run for this run (%s)", e)
    return out
