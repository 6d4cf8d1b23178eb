"""Atomic checkpoints (learner.checkpoint): save/load, corrupt files, interrupted writes."""

from __future__ import annotations

import collections
import io
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from learner import checkpoint
from learner.checkpoint import CheckpointError, load, save_atomic

ROOT = Path(__file__).resolve().parents[2]


def sample_obj(step: int = 1) -> dict:
    g = torch.Generator().manual_seed(step)
    return {
        "format": 1,
        "step": step,
        "name": "ddfg",
        "model": {"w": torch.randn(4, 3, generator=g), "b": torch.zeros(3)},
        "history": [1.0, 2.5],
        "flags": {"ok": True, "none": None},
    }


def assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], dict):
            assert_same(a[k], b[k])
        elif isinstance(a[k], torch.Tensor):
            assert torch.equal(a[k], b[k])
        else:
            assert a[k] == b[k]


def leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if ".tmp" in p.name)


def test_save_then_load_round_trip(tmp_path):
    path = tmp_path / "run" / "checkpoints" / "latest.pt"  # parents are created
    obj = sample_obj()
    save_atomic(obj, path)
    assert path.is_file()
    assert_same(load(path), obj)
    assert leftovers(path.parent) == []
    # plain torch.load(weights_only=True) reads it too (no pickled code), with its digest
    plain = torch.load(path, weights_only=True)
    assert plain.pop("digest") == checkpoint.digest(obj)
    assert_same(plain, obj)


def test_save_overwrites_previous(tmp_path):
    path = tmp_path / "latest.pt"
    save_atomic(sample_obj(1), path)
    save_atomic(sample_obj(2), str(path))  # str paths work
    assert load(str(path))["step"] == 2
    assert leftovers(tmp_path) == []


def test_missing_file(tmp_path):
    path = tmp_path / "nope.pt"
    with pytest.raises(CheckpointError, match="no checkpoint") as ei:
        load(path)
    assert str(path) in str(ei.value)
    assert issubclass(CheckpointError, ValueError)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty", "flip"])
def test_corrupt_file_names_the_path(tmp_path, damage):
    path = tmp_path / "latest.pt"
    save_atomic(sample_obj(), path)
    data = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(b"this is not a checkpoint\x00\xff" * 50)
    elif damage == "empty":
        path.write_bytes(b"")
    else:  # zip header destroyed
        path.write_bytes(b"\x00" * 8 + data[8:])
    with pytest.raises(CheckpointError) as ei:
        load(path)
    assert str(path) in str(ei.value)


@pytest.mark.parametrize(
    "obj",
    [{"step": 1, "model": {}}, [1, 2, 3], torch.zeros(3)],
    ids=["no-format", "list", "tensor"],
)
def test_not_a_ddfg_checkpoint(tmp_path, obj):
    path = tmp_path / "other.pt"
    torch.save(obj, path)
    with pytest.raises(CheckpointError, match="format") as ei:
        load(path)
    assert str(path) in str(ei.value)


def test_pickled_code_is_refused(tmp_path):
    """weights_only loading: an arbitrary pickled object never gets unpickled."""
    path = tmp_path / "evil.pt"
    torch.save({"format": 1, "obj": collections.Counter(a=1), "fn": os.getcwd}, path)
    with pytest.raises(CheckpointError) as ei:
        load(path)
    assert str(path) in str(ei.value)


def _half_writing_save(real_save):
    """A torch.save that writes half of the real bytes, then fails."""

    def fake(obj, f, *args, **kwargs):
        buf = io.BytesIO()
        real_save(obj, buf)
        data = buf.getvalue()
        f.write(data[: len(data) // 2])
        f.flush()
        raise RuntimeError("disk full (simulated)")

    return fake


def test_failed_write_keeps_previous_and_removes_temp(tmp_path, monkeypatch):
    path = tmp_path / "latest.pt"
    save_atomic(sample_obj(1), path)
    monkeypatch.setattr(checkpoint.torch, "save", _half_writing_save(torch.save))
    with pytest.raises(RuntimeError, match="simulated"):
        save_atomic(sample_obj(2), path)
    monkeypatch.undo()
    assert load(path)["step"] == 1
    assert leftovers(tmp_path) == []
    save_atomic(sample_obj(3), path)  # and the next save works
    assert load(path)["step"] == 3


def test_failed_rename_keeps_previous_and_removes_temp(tmp_path, monkeypatch):
    path = tmp_path / "latest.pt"
    save_atomic(sample_obj(1), path)

    def boom(src, dst):
        raise OSError("rename failed (simulated)")

    monkeypatch.setattr(checkpoint.os, "replace", boom)
    with pytest.raises(OSError, match="simulated"):
        save_atomic(sample_obj(2), path)
    monkeypatch.undo()
    assert load(path)["step"] == 1
    assert leftovers(tmp_path) == []


def test_first_save_failing_leaves_no_target(tmp_path, monkeypatch):
    path = tmp_path / "latest.pt"
    monkeypatch.setattr(checkpoint.torch, "save", _half_writing_save(torch.save))
    with pytest.raises(RuntimeError):
        save_atomic(sample_obj(1), path)
    monkeypatch.undo()
    assert not path.exists() and leftovers(tmp_path) == []
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load(path)


KILLED_WRITER = textwrap.dedent("""
    import io, sys, time
    import torch
    from learner import checkpoint

    real_save = torch.save

    def slow_save(obj, f, *args, **kwargs):
        buf = io.BytesIO()
        real_save(obj, buf)
        data = buf.getvalue()
        f.write(data[: len(data) // 2])
        f.flush()
        print("HALF", flush=True)
        time.sleep(60)  # killed here, mid-write
        f.write(data[len(data) // 2:])

    checkpoint.torch.save = slow_save
    big = {"format": 1, "step": 2, "w": torch.ones(2_000_000)}
    checkpoint.save_atomic(big, sys.argv[1])
    print("DONE", flush=True)
""")


def test_sigkill_mid_write_never_corrupts_target(tmp_path):
    path = tmp_path / "latest.pt"
    save_atomic(sample_obj(1), path)
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    proc = subprocess.Popen(
        [sys.executable, "-c", KILLED_WRITER, str(path)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        text=True,
    )
    try:
        line = proc.stdout.readline()
        assert line.strip() == "HALF", proc.stderr.read()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    # the target is the previous, complete checkpoint
    assert load(path)["step"] == 1
    # the half-written data went to a temp file beside it (never the target), and that
    # file really is unloadable
    stale = [tmp_path / n for n in leftovers(tmp_path)]
    assert len(stale) == 1 and stale[0].name.startswith(".latest.pt.tmp")
    with pytest.raises(CheckpointError):
        load(stale[0])
    # a later save (another process id) still replaces the target cleanly
    save_atomic(sample_obj(3), path)
    assert load(path)["step"] == 3


def test_stale_temp_files_of_dead_writers_are_removed(tmp_path):
    from learner.checkpoint import save_atomic

    target = tmp_path / "latest.pt"
    stale = tmp_path / ".latest.pt.tmp-999999999"  # no such pid
    stale.write_bytes(b"half a checkpoint")
    alive = tmp_path / f".latest.pt.tmp-{os.getppid()}"  # a live writer's file is kept
    alive.write_bytes(b"in progress")
    save_atomic({"format": "x"}, target)
    assert target.exists() and not stale.exists() and alive.exists()


# --- digest, previous.pt, a full disk -------------------------------------------------------


def test_a_flipped_byte_in_a_tensor_fails_the_digest(tmp_path):
    """torch.load itself reads such a file without complaint: only the digest sees it."""
    path = tmp_path / "latest.pt"
    obj = sample_obj()
    save_atomic(obj, path)
    data = bytearray(path.read_bytes())
    at = data.find(obj["model"]["w"].numpy().tobytes())
    assert at > 0
    data[at + 5] ^= 0x01
    path.write_bytes(data)
    torch.load(path, weights_only=True)  # loads: the zip's CRCs are not checked
    with pytest.raises(CheckpointError, match="digest") as ei:
        load(path)
    assert str(path) in str(ei.value)


def test_a_checkpoint_from_before_the_digest_still_loads(tmp_path):
    path = tmp_path / "old.pt"
    torch.save(sample_obj(), path)
    assert_same(load(path), sample_obj())


def test_writing_latest_keeps_previous_and_a_damaged_latest_falls_back_to_it(tmp_path):
    path = tmp_path / "latest.pt"
    prev = checkpoint.previous_path(path)
    assert checkpoint.load_latest(path) is None  # neither yet
    save_atomic(sample_obj(1), path, previous=prev)
    assert not prev.exists()
    save_atomic(sample_obj(2), path, previous=prev)
    assert load(prev)["step"] == 1 and load(path)["step"] == 2
    assert leftovers(tmp_path) == []
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x40
    path.write_bytes(data)
    damage = []
    state, used = checkpoint.load_latest(path, lambda what, detail: damage.append((what, detail)))
    assert used == prev and state["step"] == 1
    assert [w for w, _ in damage] == ["checkpoint_corrupt"] and str(path) in damage[0][1]
    prev.write_bytes(b"garbage")  # both damaged: an error naming both
    with pytest.raises(CheckpointError, match="no loadable checkpoint") as ei:
        checkpoint.load_latest(path)
    assert str(path) in str(ei.value) and str(prev) in str(ei.value)
    # a damaged latest.pt with no previous.pt: nothing to fall back on, said once (the error)
    prev.unlink()
    damage.clear()
    with pytest.raises(CheckpointError, match="no loadable checkpoint"):
        checkpoint.load_latest(path, lambda what, detail: damage.append((what, detail)))
    assert damage == []


def test_a_full_disk_raises_enospc_and_keeps_the_checkpoint_before(small_tmpfs):
    import errno

    path = small_tmpfs / "latest.pt"
    prev = checkpoint.previous_path(path)
    save_atomic(sample_obj(1), path, previous=prev)
    big = {**sample_obj(2), "w": torch.ones(400_000)}  # 1.6 MB: does not fit
    with pytest.raises(OSError) as ei:
        save_atomic(big, path, previous=prev)
    assert ei.value.errno == errno.ENOSPC, ei.value
    assert load(path)["step"] == 1 and not prev.exists()
    assert leftovers(small_tmpfs) == []  # its temp file is gone: the space is free again
