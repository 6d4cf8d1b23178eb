"""The env tests' shared setup."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session", autouse=True)
def smax_compile_cache(tmp_path_factory):
    """SMAX's compiled functions go to a directory of this session, not ~/.cache (a test
    that needs its own cold cache sets DDFG_JAX_CACHE for its child process)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DDFG_JAX_CACHE", str(tmp_path_factory.mktemp("jax-cache")))
        yield
