"""What the learner keeps across its deaths, and what it does when that is damaged.

The checkpoint (``learner.checkpoint``: ``latest.pt``, ``previous.pt``, a digest) and the
on-disk Q replay (``learner.store``, ``replay.persist``) are opened here for
``LearnerLoop``. Damage found on loading (a torn or corrupt replay segment, a corrupt
checkpoint) is counted in ``ddfg_state_damaged_total{what}`` and said in one log line; the
run goes on with what is whole. A write that fails (a full disk) stops the run: the error
becomes one ``StateWriteError`` line naming the file and the last good checkpoint.
"""

from __future__ import annotations

import collections
import errno
import logging
from pathlib import Path

from learner import checkpoint as ckpt
from learner.store import ReplayStore

log = logging.getLogger("ddfg.learner")


class StateWriteError(OSError):
    """A checkpoint, replay segment or record could not be written (a full disk): the run
    stops; the message names the file and the checkpoint it can resume from."""


def persist_on(cfg) -> bool:
    """``replay.persist`` resolved: "auto" is on in every mode but local."""
    p = cfg.replay.persist
    return cfg.run.mode != "local" if p == "auto" else bool(p)


class Damage:
    """Counts damaged state by ``what`` (and in Prometheus), one log line each."""

    def __init__(self, metrics=None):
        self.metrics = metrics
        self.counts: collections.Counter[str] = collections.Counter()

    def __call__(self, what: str, detail: str) -> None:
        self.counts[what] += 1
        if self.metrics is not None:
            self.metrics.damaged.labels(what=what).inc()
        log.warning("damaged state (%s): %s", what, detail)


def open_store(cfg, replay, *, resume: bool, damage: Damage, metrics=None):
    """The run's ``ReplayStore`` (None with ``replay.persist`` off), loaded (a resumed run)
    or emptied (a new one), writing from now on."""
    root = Path(cfg.run.dir) / "replay"
    if not persist_on(cfg):
        if resume and any(root.glob("seg-*.rpl")):
            log.warning("replay.persist is off: the replay kept in %s is not read", root)
        return None
    store = ReplayStore(root, replay, on_damage=damage, metrics=metrics)
    if not resume:
        for old in [*root.glob("seg-*.rpl"), *root.glob("seg-*.rpl.damaged")]:
            old.unlink()  # a new run in this directory starts with an empty replay
    if store.load():
        first, last = replay.id_range()
        log.info(
            "replay: %d episodes (ids %d..%d) reloaded from %s in %.2f s",
            len(replay),
            first,
            last,
            root,
            store.load_s,
        )
    store.attach()
    return store


def replay_status(replay, store) -> dict:
    """The Q replay's size and ids (a resumed run's first metrics line carries them)."""
    ids = replay.id_range()
    out = {
        "replay_episodes": len(replay),
        "replay_first_id": None if ids is None else ids[0],
        "replay_last_id": None if ids is None else ids[1],
    }
    if store is not None:
        out["replay_reload_s"] = round(store.load_s, 3)
    return out


def write_failure(e: OSError, what: str, ckpt_path: Path, env_steps: int) -> StateWriteError:
    """The one line a failed write stops the run with."""
    kind = "disk full" if e.errno == errno.ENOSPC else "write failed"
    good = ckpt_path if ckpt_path.exists() else ckpt.previous_path(ckpt_path)
    err = StateWriteError(
        f"{kind}: could not write {what} ({e.strerror or e}); the run stopped at "
        f"env_steps={env_steps}, its last good checkpoint is {good}"
    )
    err.errno = e.errno
    return err


def close_after_failure(loop) -> None:
    """``LearnerLoop.close`` after a failed write: stop the threads, write nothing more."""
    if loop._eval_pool is not None:
        loop._eval_pool.shutdown(wait=False, cancel_futures=True)
    if loop.store is not None:
        loop.store.close(timeout_s=5.0, abandon=True)
    try:
        loop.log.close()
    except OSError:
        pass  # its last line did not fit either
    for logger in loop.loggers:
        try:
            logger.close()
        except Exception:
            pass  # nothing more is written after a failed write


def is_write_failure(e: BaseException) -> bool:
    """A full disk or quota (ENOSPC, EDQUOT), or an error the replay store raised."""
    return isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT, errno.EIO)
