"""Atomic checkpoints that load with ``torch.load(weights_only=True)`` (no pickle of code).

Each carries ``digest``: a SHA-256 over its content (every tensor's bytes, every value), so a
flipped byte anywhere is found on loading, not only one that breaks the zip or the pickle.
Writing ``latest.pt`` keeps the one it replaces as ``previous.pt`` (``save_atomic(...,
previous=...)``), which ``load_latest`` falls back to when the latest is damaged.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path

import torch

DIGEST = "digest"


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, or belongs to another config."""


def save_atomic(obj: dict, path: str | Path, *, previous: str | Path | None = None) -> None:
    """Write ``obj`` and its digest to a temp file in the same directory, fsync, then
    rename over ``path``: a write killed halfway leaves the previous file intact.
    ``previous``: first keep the file ``path`` holds now under this name (a hard link:
    ``path`` exists throughout). A failed write (a full disk) raises its OSError."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_temps(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as raw:
            f = _Writes(raw)
            try:
                torch.save({**obj, DIGEST: digest(obj)}, f)
            except Exception:
                if f.error is not None:  # torch wraps the file's error in its own
                    raise f.error from None
                raise
            raw.flush()
            os.fsync(raw.fileno())
        if previous is not None and path.exists():
            prev = Path(previous)
            link = prev.with_name(f".{prev.name}.tmp-{os.getpid()}")
            link.unlink(missing_ok=True)
            os.link(path, link)
            os.replace(link, prev)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


class _Writes:
    """A file for ``torch.save`` that remembers the OSError of a failed write."""

    def __init__(self, f):
        self.f, self.error = f, None

    def write(self, b) -> int:
        try:
            return self.f.write(b)
        except OSError as e:
            self.error = e
            raise

    def flush(self) -> None:
        self.f.flush()


def digest(obj) -> str:
    """SHA-256 over ``obj`` (without its own ``digest``): dict keys and values, lists,
    every tensor's dtype, shape and bytes, and the repr of every other value."""
    h = hashlib.sha256()
    _feed(h, {k: v for k, v in obj.items() if k != DIGEST} if isinstance(obj, dict) else obj)
    return h.hexdigest()


def _feed(h, x) -> None:
    if isinstance(x, dict):
        h.update(b"{%d" % len(x))
        for k in sorted(x, key=repr):
            _feed(h, k)
            _feed(h, x[k])
    elif isinstance(x, (list, tuple)):
        h.update(b"[%d" % len(x))
        for v in x:
            _feed(h, v)
    elif isinstance(x, torch.Tensor):
        t = x.detach().cpu().contiguous()
        h.update(f"T{t.dtype}{tuple(t.shape)}".encode())
        if t.numel():
            h.update(t.reshape(-1).view(torch.uint8).numpy())
    else:
        h.update(f"V{type(x).__name__}:{x!r};".encode())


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
    if DIGEST in obj:  # (checkpoints from before the digest have none)
        stored = obj.pop(DIGEST)
        if digest(obj) != stored:
            raise CheckpointError(f"checkpoint {path} is corrupt: its digest does not match")
    return obj


def previous_path(path: str | Path) -> Path:
    """Where ``latest.pt``'s predecessor is kept: ``previous.pt`` beside it."""
    return Path(path).with_name("previous.pt")


def load_latest(
    path: str | Path, on_damage: Callable[[str, str], None] | None = None
) -> tuple[dict, Path] | None:
    """(checkpoint, its path): ``path`` if it loads and its digest matches, else the
    ``previous.pt`` beside it (each damaged one reported to ``on_damage(what, detail)``);
    None when neither exists; ``CheckpointError`` naming both when neither loads."""
    path = Path(path)
    errors = []
    found = [p for p in (path, previous_path(path)) if p.exists()]
    for i, p in enumerate(found):
        try:
            return load(p), p
        except CheckpointError as e:
            errors.append(str(e))
            # said once: here when another file is tried, else by the error below
            if on_damage is not None and i + 1 < len(found):
                on_damage("checkpoint_corrupt", f"{e}; trying {found[i + 1].name}")
    if errors:
        raise CheckpointError("no loadable checkpoint: " + "; ".join(errors))
    return None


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
