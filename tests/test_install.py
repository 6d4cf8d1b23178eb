"""`pip install .` (not editable) gives a working `ddfg` outside the checkout.

The configs and the paper's curves are package data: an installed package must find them
without the repository beside it. One wheel is built from the checkout, installed with
--no-deps into a fresh venv that sees the test venv's third-party packages (a path line, so
the test venv's editable finder for this project is not loaded), and `ddfg train` and
`ddfg compare` run from a directory outside the checkout.
"""

from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.slow


def _run(cmd, cwd, env=None, timeout=600):
    res = subprocess.run(
        cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )
    assert res.returncode == 0, f"{cmd} failed ({res.returncode}):\n{res.stdout}\n{res.stderr}"
    return res.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(python, ddfg console script, a work dir outside the checkout) of a non-editable
    install of this checkout."""
    tmp = tmp_path_factory.mktemp("install")
    # build from a copy of the tracked files: setuptools writes build/ and *.egg-info beside
    # its source, and the checkout must not change under a test
    src = tmp / "src"
    tracked = (
        _run(["git", "ls-files", "-z"], cwd=ROOT).split("\0") if (ROOT / ".git").exists() else []
    )
    if not tracked:
        pytest.skip("not a git checkout: no list of the tracked files to build from")
    wanted = ("pyproject.toml", "README.md", "ddfg/", "protocol/", "actors/", "learner/", "launch/")
    for rel in filter(None, tracked):
        if not rel.startswith(wanted):
            continue
        f = ROOT / rel
        if f.is_file() and not f.is_symlink():
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(f, src / rel)
    wheels = tmp / "wheels"
    _run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
         "--disable-pip-version-check", "-q", "-w", str(wheels), str(src)],
        cwd=tmp,
    )  # fmt: skip
    (wheel,) = wheels.glob("ddfg-*.whl")
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=tmp)
    py = venv / "bin" / "python"
    purelib = _run([str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], tmp)
    # the test venv's third-party packages as a plain path entry: its .pth files (the
    # editable finder that maps `ddfg` to this checkout) are not processed from there
    (Path(purelib.strip()) / "test-venv.pth").write_text("\n".join(site.getsitepackages()))
    _run(
        [sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index",
         "--disable-pip-version-check", "-q", str(wheel)],
        cwd=tmp,
    )  # fmt: skip
    work = tmp / "elsewhere"
    work.mkdir()
    return py, venv / "bin" / "ddfg", work


def _env():
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONSAFEPATH")}
    env["OMP_NUM_THREADS"] = "1"
    return env


def test_the_installed_package_is_not_the_checkout(installed):
    py, _, work = installed
    where = _run([str(py), "-c", "import ddfg, launch; print(ddfg.__file__, launch.__file__)"],
                 work, _env()).split()  # fmt: skip
    for f in where:
        assert not Path(f).resolve().is_relative_to(ROOT), where
    # and the package data came with it
    code = "from ddfg.config import CONFIG_DIR; print(CONFIG_DIR)"
    configs = Path(_run([str(py), "-c", code], work, _env()).strip())
    assert not configs.is_relative_to(ROOT)
    assert (configs / "default.yaml").is_file() and (
        configs / "recipes" / "codes-rules.yaml"
    ).is_file()


def test_train_and_compare_from_outside_the_checkout(installed):
    _, ddfg, work = installed
    run = work / "runs" / "tiny"
    _run(
        [str(ddfg), "train", "run.mode=local", "run.total_env_steps=2000", "run.progress=false",
         f"run.dir={run}", "eval.episodes=2", "metrics.port=0"],
        work, _env(),
    )  # fmt: skip
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert lines[-1]["env_steps"] >= 2000
    assert any("test_return_mean" in x for x in lines)
    out = _run(
        [str(ddfg), "compare", str(run), "--paper", "p=-1_r=0", "--out", str(work / "c.png")],
        work, _env(),
    )  # fmt: skip
    assert (work / "c.png").stat().st_size > 0
    assert "paper" in out.lower(), out
