"""Fixtures the learner's tests share."""

from __future__ import annotations

import subprocess

import pytest


@pytest.fixture
def small_tmpfs(tmp_path, request):
    """A small real tmpfs, to fill a disk for real: ``request.param`` KiB when the test
    parametrizes it indirectly, else 1 MiB (root only; skipped where mounting is not
    permitted)."""
    size_k = getattr(request, "param", 1024)
    mnt = tmp_path / "tmpfs"
    mnt.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size_k}k", "tmpfs", str(mnt)],
        capture_output=True,
        text=True,
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip() or r.returncode}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)
