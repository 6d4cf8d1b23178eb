"""Atomic checkpoints that load with ``torch.load(weights_only=True)`` (no pickle of code)."""

from __future__ import annotations

import os
from pathlib import Path

import torch


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, or belongs to another config."""


def save_atomic(obj: dict, path: str | Path) -> None:
    """Write to a temp file in the same directory, fsync, then rename over ``path``: a
    write killed halfway leaves the previous file intact."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_temps(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _remove_stale_temps(path: Path) -> None:
    """Temp files left by writers killed mid-write (their pid is gone)."""
    for tmp in path.parent.glob(f".{path.name}.tmp-*"):
        try:
            os.kill(int(tmp.name.rsplit("-", 1)[1]), 0)
        except ProcessLookupError:
            tmp.unlink(missing_ok=True)
        except (ValueError, PermissionError):
            pass


def load(path: str | Path) -> dict:
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types for truncated/garbage files
        raise CheckpointError(
            f"checkpoint {path} is corrupt or not a DDFG checkpoint: {e}"
        ) from None
    if not isinstance(obj, dict) or "format" not in obj:
        raise CheckpointError(f"checkpoint {path} is not a DDFG checkpoint (no format field)")
    return obj


def load_algo(path: str | Path, overrides: dict | None = None):
    """A checkpoint's trained algorithm -> (state, cfg, algo): its stored config (the keys it
    predates filled as the run ran them, ``overrides`` merged on top) and the algorithm
    built from it with the checkpoint's weights (for eval, render and the probe scripts)."""
    from ddfg import config as C
    from ddfg.algos import build
    from ddfg.envs.registry import env_spec

    state = load(path)
    stored = state["config"] if not overrides else C._merge(state["config"], overrides)
    cfg = C.from_dict(C.with_defaults(stored))
    algo = build(cfg, env_spec(cfg))
    algo.load_state_dict(state["learner"]["algo"])
    return state, cfg, algo
