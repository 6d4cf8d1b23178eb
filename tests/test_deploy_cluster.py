"""The multi-node cluster stack (deploy/cluster/, `make cluster-test`), checked without Docker.

The compose file's entry scripts are run here as the containers would run them, with the
environment compose gives each service, and with stand-ins for `ray` and `ddfg` that record
their arguments. Then: the custom resource every actor asks for (`run.actor_resources`, as
the learner's config loader reads it) is one the workers offer, enough on each for every
actor, and one the head does not; the head runs the learner (`ddfg train run.mode=ray`), the
workers only join the head's Ray; the actors connect to a Zenoh endpoint on the head's
hostname and the port the learner listens on; the files the scripts name are in the mount.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from ddfg import config as C

ROOT = Path(__file__).resolve().parent.parent
CLUSTER = ROOT / "deploy" / "cluster"
COMPOSE = CLUSTER / "docker-compose.yml"


def _default(value) -> str:
    """``${VAR:-default}`` -> default; ``${VAR:?msg}`` -> a stand-in (it must be set)."""
    value = str(value)
    m = re.fullmatch(r"\$\{\w+:-([^}]*)\}", value)
    if m:
        return m.group(1)
    if re.fullmatch(r"\$\{\w+:\?[^}]*\}", value):
        return "set-by-the-caller"
    return value


def _compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text())


def _mount(svc: dict) -> tuple[Path, str]:
    """The bind mount of deploy/cluster into the container: (host dir, container dir)."""
    for v in svc.get("volumes", []):
        src, _, rest = v.partition(":")
        if src.startswith("."):
            return (COMPOSE.parent / src).resolve(), rest.split(":")[0]
    raise AssertionError(f"no bind mount of the cluster scripts in {svc.get('volumes')}")


def _host_path(svc: dict, path: str) -> Path:
    host, inside = _mount(svc)
    assert path.startswith(inside + "/"), (path, inside)
    return host / path[len(inside) + 1 :]


STUB = """#!/usr/bin/env bash
python3 - "$0" "$@" <<'PY'
import json, os, sys
with open(os.environ["CALLS"], "a") as f:
    f.write(json.dumps([os.path.basename(sys.argv[1])] + sys.argv[2:]) + "\\n")
PY
"""


def _run_entry(name: str, tmp_path: Path) -> list[list[str]]:
    """Run service NAME's command as its container would (entrypoint, command, environment
    with compose's defaults), `ray`, `ddfg` and `sleep` being stand-ins; its calls."""
    svc = _compose()["services"][name]
    bin_dir = tmp_path / f"bin-{name}"
    bin_dir.mkdir()
    for tool in ("ray", "ddfg", "sleep"):
        (bin_dir / tool).write_text(STUB)
        (bin_dir / tool).chmod(0o755)
    calls = tmp_path / f"{name}.calls"
    env = {k: _default(v) for k, v in svc["environment"].items()}
    env.update(
        PATH=f"{bin_dir}:{os.environ['PATH']}",
        CALLS=str(calls),
        HOME=str(tmp_path),
        DDFG_PID_FILE=str(tmp_path / f"{name}.pid"),
    )
    argv = list(svc["entrypoint"]) + list(svc["command"])
    assert argv[0] == "bash", argv
    script = _host_path(svc, argv[1])
    assert script.is_file(), script
    subprocess.run(["bash", str(script), *argv[2:]], env=env, cwd=tmp_path, check=True, timeout=60)
    return [json.loads(x) for x in calls.read_text().splitlines()]


def _ray_start(calls: list[list[str]]) -> list[str]:
    starts = [c[2:] for c in calls if c[:2] == ["ray", "start"]]
    assert len(starts) == 1, calls
    return starts[0]


def _opt(args: list[str], name: str) -> str | None:
    for a in args:
        if a.startswith(f"--{name}="):
            return a.split("=", 1)[1]
    return None


def _overrides(train: list[str]) -> tuple[list[str], dict]:
    """``ddfg train [flags] --config F k=v ...`` -> (the key=value words, the flags)."""
    flags, kv, it = {}, [], iter(train[1:])
    for a in it:
        if a.startswith("--"):
            flags[a] = None if a in ("--resume",) else next(it)
        else:
            kv.append(a)
    return kv, flags


@pytest.fixture(scope="module")
def entries(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cluster")
    return {n: _run_entry(n, tmp) for n in ("head", "worker1", "worker2")}


def test_the_stack_is_a_head_and_two_workers_on_their_own_internal_network():
    compose = _compose()
    assert set(compose["services"]) == {"head", "worker1", "worker2"}
    nets = compose["networks"]
    assert list(nets) == ["cluster"] and nets["cluster"].get("internal") is True
    for name, svc in compose["services"].items():
        assert svc["networks"] == ["cluster"], name
        assert "ports" not in svc, f"{name} publishes a port: test traffic leaves the network"
        assert _default(svc["image"]) == "ddfg:latest", name  # the offline path's image
        # a killed worker must stay lost (no restart policy brings the node back)
        assert svc.get("restart", "no") == "no", name
    assert compose["services"]["head"]["hostname"] == "head"
    # the run dir (checkpoints, the on-disk replay) outlives the learner process
    assert any(v.startswith("runs:/runs") for v in compose["services"]["head"]["volumes"])


def test_the_head_runs_the_learner_and_the_workers_only_join(entries):
    head = entries["head"]
    trains = [c for c in head if c[:2] == ["ddfg", "train"]]
    assert len(trains) == 1, head  # the stand-in exits 0 (the budget): the loop ends
    kv, flags = _overrides(trains[0][1:])
    assert flags["--ray-address"] == "auto"  # the head's own Ray, started just before
    assert head.index(["ray", "start", *_ray_start(head)]) < head.index(trains[0])
    assert "--head" in _ray_start(head)
    cfg = C.load_config(str(_host_path(_compose()["services"]["head"], flags["--config"])), kv)
    assert cfg.run.mode == "ray" and cfg.run.dir.startswith("/runs/")
    for w in ("worker1", "worker2"):
        assert not [c for c in entries[w] if c[0] == "ddfg"], entries[w]
        args = _ray_start(entries[w])
        assert "--head" not in args and "--block" in args
        assert _opt(args, "address") == "head:6379" == f"head:{_opt(_ray_start(head), 'port')}"


def test_the_actors_ask_for_a_resource_only_the_workers_offer(entries):
    head = entries["head"]
    train = next(c for c in head if c[:2] == ["ddfg", "train"])
    kv, flags = _overrides(train[1:])
    cfg = C.load_config(str(_host_path(_compose()["services"]["head"], flags["--config"])), kv)
    asked = cfg.run.actor_resources
    assert asked, "run.actor_resources is empty: the actors could land on the head"
    assert _opt(_ray_start(head), "resources") is None, "the head offers custom resources"
    for w in ("worker1", "worker2"):
        args = _ray_start(entries[w])
        offered = json.loads(_opt(args, "resources"))
        cpus = float(_opt(args, "num-cpus"))
        for name, each in asked.items():
            # one worker holds every actor when the other is lost
            assert offered.get(name, 0) >= each * cfg.run.num_actors, (w, name, offered)
        assert cpus >= cfg.run.num_actors, (w, cpus)


def test_actors_reach_the_learner_on_the_heads_hostname(entries):
    train = next(c for c in entries["head"] if c[:2] == ["ddfg", "train"])
    kv, flags = _overrides(train[1:])
    cfg = C.load_config(str(_host_path(_compose()["services"]["head"], flags["--config"])), kv)
    listen_host, _, listen_port = cfg.transport.listen.removeprefix("tcp/").rpartition(":")
    assert listen_host == "0.0.0.0"  # reachable from the workers, not loopback
    host, _, port = cfg.transport.connect.removeprefix("tcp/").rpartition(":")
    assert host == _compose()["services"]["head"]["hostname"] and port == listen_port
    assert cfg.metrics.port == 9100  # where cluster-test.sh's probe reads it, in the head
    assert ":9100/metrics" in (CLUSTER / "probe.py").read_text()


def test_the_learner_is_restarted_with_resume_after_a_signal_death(tmp_path):
    """head.sh's loop: a learner that dies by a signal (exit 137) starts again with --resume
    once the run dir holds its config; a clean end (exit 0) ends the loop."""
    svc = _compose()["services"]["head"]
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in ("ray", "sleep"):
        (bin_dir / tool).write_text(STUB)
        (bin_dir / tool).chmod(0o755)
    run_dir = tmp_path / "runs" / "r"
    (bin_dir / "ddfg").write_text(
        STUB
        + f"mkdir -p {shlex.quote(str(run_dir))}; touch {shlex.quote(str(run_dir))}/config.yaml\n"
        + 'n=$(grep -c \'"ddfg"\' "$CALLS"); (( n >= 3 )) && exit 0; kill -9 $$\n'
    )
    (bin_dir / "ddfg").chmod(0o755)
    calls = tmp_path / "calls"
    env = {k: _default(v) for k, v in svc["environment"].items()}
    script = _host_path(svc, svc["command"][0]).read_text().replace("/runs/", f"{tmp_path}/runs/")
    (tmp_path / "head.sh").write_text(script)
    env.update(
        PATH=f"{bin_dir}:{os.environ['PATH']}",
        CALLS=str(calls),
        RUN_ID="r",
        DDFG_PID_FILE=str(tmp_path / "pid"),
    )
    out = subprocess.run(
        ["bash", str(tmp_path / "head.sh")], env=env, capture_output=True, text=True, timeout=60
    )
    trains = [json.loads(x) for x in calls.read_text().splitlines() if '"ddfg"' in x]
    assert len(trains) == 3, out.stdout
    assert "--resume" not in trains[0] and all("--resume" in t for t in trains[1:]), trains
    assert out.stdout.count("restarting it with --resume") == 2, out.stdout


def test_cluster_test_is_bounded_offline_and_tears_down():
    make = (ROOT / "Makefile").read_text()
    rule = re.search(r"^cluster-test:\n\t(.+)$", make, re.M).group(1)
    m = re.fullmatch(r"timeout -k (\d+) (\d+) bash deploy/cluster/cluster-test\.sh", rule)
    assert m and int(m.group(1)) + int(m.group(2)) <= 900, rule  # at most 15 minutes
    test = (CLUSTER / "cluster-test.sh").read_text()
    assert "deploy/build-images.sh" in test  # the offline image path (--network none)
    assert "export COMPOSE_FILE=deploy/cluster/docker-compose.yml" in test
    assert "up -d --no-build" in test
    assert re.search(r"down -v\b", test) and "trap teardown EXIT" in test
    assert 'docker kill "$W1"' in test  # a node lost, not stopped
    assert 'bash -c \'kill -9 "$1"\' _ "$pid"' in test  # the learner's process, SIGKILL
    assert re.search(r"^REPLACE_S=\$\{CLUSTER_TEST_REPLACE_S:-60\}", test, re.M)


def test_the_image_carries_ray():
    """The offline wheelhouse (build-images.sh) and the default path (Dockerfile) install
    the `ray` extra: the cluster's containers run `ray start`."""
    script = (ROOT / "deploy" / "build-images.sh").read_text()
    assert re.search(r"^EXTRAS=\$\{EXTRAS:-ray\}$", script, re.M)
    code = re.search(r"^req=\$\(\"\$PY\" - \"\$EXTRAS\" <<'EOF'\n(.*?)^EOF$", script, re.M | re.S)
    assert code, "build-images.sh: no requirement list passed EXTRAS"
    out = subprocess.run(
        [sys.executable, "-", "ray"],
        input=code.group(1),
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert any(r.startswith("ray") for r in out), out
    dockerfile = (ROOT / "deploy" / "Dockerfile").read_text()
    assert re.search(r"^ARG EXTRAS=ray$", dockerfile, re.M)
