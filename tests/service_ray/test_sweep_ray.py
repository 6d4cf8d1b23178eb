"""``ddfg sweep --ray-address``: each run a Ray task on a local ``ray start --head``, its
actors Ray actors; both runs finish, and a second call skips them."""

from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

pytest.importorskip("ray", reason="ray is not installed (pip install -e '.[ray]')")

from ddfg.records import read_jsonl  # noqa: E402
from tests.service_ray.raytools import (  # noqa: E402
    ROOT,
    TINY,
    RayEnv,
    RayHead,
    free_port,
    wait_until,
)

# one Ray cluster on the machine at a time, whatever the pytest-xdist workers
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]


@pytest.mark.timeout(400)
def test_a_sweep_runs_as_ray_tasks_on_a_cluster(tmp_path):
    renv = RayEnv()
    try:
        head = RayHead(renv, num_cpus=4)  # per run: its task (learner) + 1 actor
        base = [t for t in TINY if not t.startswith("run.num_actors")]
        sweep = {
            "name": "ray-tiny",
            "base": [*base, "run.num_actors=1", "run.total_env_steps=400", "metrics.port=0"],
            "axes": {
                "graph": {
                    "uni": ["algo.graph_policy=random"],
                    "learned": ["algo.graph_policy=learned"],
                }
            },
            "seeds": [0],
            "max_parallel": 2,
        }
        path = tmp_path / "sweep.yaml"
        path.write_text(yaml.safe_dump(sweep, sort_keys=False))
        out = tmp_path / "runs"
        cmd = [sys.executable, "-m", "launch.cli", "sweep", "--config", str(path)]
        cmd += ["--out", str(out), "--ray-address", head.address, "--port-base", str(free_port())]
        p = subprocess.run(cmd, env=renv.env, cwd=ROOT, capture_output=True, text=True, timeout=300)
        logs = {
            n: (out / f"{n}.log").read_text()[-3000:]
            for n in ("uni-s0", "learned-s0")
            if (out / f"{n}.log").exists()
        }
        assert p.returncode == 0, (p.stdout, p.stderr[-3000:], logs)
        assert "2 of 2 runs done" in p.stdout
        for name in ("uni-s0", "learned-s0"):
            lines = read_jsonl(out / name / "metrics.jsonl")
            assert lines[-1]["env_steps"] >= 400 and any(r.get("updates", 0) for r in lines)
            assert yaml.safe_load((out / name / "config.yaml").read_text())["run"]["mode"] == "ray"
        again = subprocess.run(
            cmd, env=renv.env, cwd=ROOT, capture_output=True, text=True, timeout=120
        )
        assert again.returncode == 0 and again.stdout.count("skipped") == 2, again.stdout
        assert wait_until(lambda: not renv.actor_pids(), 15), renv.actor_pids()
        assert head.alive()
    finally:
        renv.close()
