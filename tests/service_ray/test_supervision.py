"""``launch.ray_cluster.RayActors``'s watch over its actors, against a stand-in for Ray (no Ray
needed): a ``run`` that raised is called again after a backoff, an actor Ray gave up on is
made anew (under a new name), one whose ``run`` returned stays stopped, ``stop`` kills all."""

from __future__ import annotations

import threading
import time
import types

from ddfg import config as C
from launch import ray_cluster as L


class RayActorError(Exception):
    pass


class FakeRef:
    def __init__(self, outcome):
        self.outcome = outcome


class FakeRay:
    exceptions = types.SimpleNamespace(RayActorError=RayActorError)

    def __init__(self, scripts: dict[int, list]):
        self.scripts = scripts  # actor id -> outcomes of its successive `run` calls
        self.lock = threading.Lock()
        self.made: list[tuple[int, str]] = []
        self.killed: list[object] = []

    def cluster_resources(self):
        return {"CPU": 8.0}

    def wait(self, refs, num_returns=1, timeout=None):
        return list(refs)[:num_returns], list(refs)[num_returns:]

    def get(self, ref):
        if isinstance(ref.outcome, BaseException):
            raise ref.outcome
        return ref.outcome

    def kill(self, handle, no_restart=True):
        self.killed.append(handle)


class FakeHandle:
    def __init__(self, ray: FakeRay, actor_id: int):
        outer = self

        class _Run:
            def remote(self_inner):
                with ray.lock:
                    script = ray.scripts[outer.actor_id]
                    outcome = script.pop(0) if script else None
                return FakeRef(outcome)

        self.actor_id = actor_id
        self.run = _Run()


def test_watch_restarts_failed_runs_remakes_dead_actors_and_leaves_finished_ones(monkeypatch):
    fake = FakeRay(
        {
            0: [RuntimeError("no weights"), RuntimeError("again"), None],
            1: [RayActorError("node lost"), None],
        }
    )

    class FakeCls:
        def options(self, **opts):
            def remote(cfg_dict, i):
                fake.made.append((i, opts["name"]))
                return FakeHandle(fake, i)

            return types.SimpleNamespace(remote=remote)

    monkeypatch.setattr(L, "_import_ray", lambda: fake)
    monkeypatch.setattr(L, "_ray_actor_class", lambda: FakeCls())
    cfg = C.Config()
    cfg.run.id, cfg.run.num_actors = "sup", 2
    group = L.RayActors(cfg, "tcp/127.0.0.1:7447", backoff_s=0.01, max_backoff_s=0.05)
    assert group.cfg_dict["transport"]["connect"] == "tcp/127.0.0.1:7447"
    group.start()
    deadline = time.monotonic() + 10
    while group.finished != {0, 1} and time.monotonic() < deadline:
        time.sleep(0.01)
    group.stop(grace_s=0)
    assert group.finished == {0, 1}
    assert group.retries == {0: 2, 1: 1}
    # actor 1 was made anew under a new name; actor 0 kept its actor
    assert fake.made == [
        (0, "ddfg-sup-actor-0"),
        (1, "ddfg-sup-actor-1"),
        (1, "ddfg-sup-actor-1-1"),
    ]
    assert len(fake.killed) == 3  # the dead actor 1, then both at stop
    assert not fake.scripts[0] and not fake.scripts[1]
