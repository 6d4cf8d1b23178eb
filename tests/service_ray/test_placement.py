"""``run.actor_resources``: the Ray custom resources each actor asks for (deploy/cluster/
places the actors on the worker nodes with it), against a stand-in for Ray (no Ray needed)."""

from __future__ import annotations

import logging
import types

import pytest

from ddfg import config as C
from launch import ray_cluster as L


class FakeRay:
    def __init__(self, offered: dict):
        self.offered = offered
        self.made: list[dict] = []

    def cluster_resources(self):
        return dict(self.offered)

    def wait(self, refs, num_returns=1, timeout=None):
        return [], list(refs)

    def kill(self, handle, no_restart=True):
        pass


def _group(monkeypatch, offered: dict, resources: dict) -> tuple[FakeRay, L.RayActors]:
    fake = FakeRay(offered)

    class FakeCls:
        def options(self, **opts):
            fake.made.append(opts)
            run = types.SimpleNamespace(remote=lambda: object())
            return types.SimpleNamespace(remote=lambda cfg_dict, i: types.SimpleNamespace(run=run))

    monkeypatch.setattr(L, "_import_ray", lambda: fake)
    monkeypatch.setattr(L, "_ray_actor_class", lambda: FakeCls())
    cfg = C.load_config(None, {"run": {"id": "pl", "num_actors": 3, "actor_resources": resources}})
    return fake, L.RayActors(cfg, "tcp/head:7447")


def test_each_actor_asks_for_the_configured_resources(monkeypatch, caplog):
    fake, group = _group(monkeypatch, {"CPU": 8.0, "ddfg_actor_node": 8.0}, {"ddfg_actor_node": 1})
    with caplog.at_level(logging.WARNING, logger="launch.ray_cluster"):
        group.start()
        group.stop(grace_s=0)
    assert [o["resources"] for o in fake.made] == [{"ddfg_actor_node": 1}] * 3
    assert all(o["scheduling_strategy"] == "SPREAD" for o in fake.made)
    assert not caplog.records  # enough of everything: nothing to say


def test_no_actor_resources_keeps_the_cpu_only_placement(monkeypatch):
    fake, group = _group(monkeypatch, {"CPU": 8.0}, {})
    group.start()
    group.stop(grace_s=0)
    assert len(fake.made) == 3 and all("resources" not in o for o in fake.made)


def test_a_cluster_short_of_the_resource_is_said(monkeypatch, caplog):
    fake, group = _group(monkeypatch, {"CPU": 8.0, "ddfg_actor_node": 2.0}, {"ddfg_actor_node": 1})
    with caplog.at_level(logging.WARNING, logger="launch.ray_cluster"):
        group.start()
        group.stop(grace_s=0)
    said = [r.getMessage() for r in caplog.records]
    assert len(said) == 1 and "2 ddfg_actor_node" in said[0] and "need 3" in said[0], said


@pytest.mark.parametrize(
    "resources",
    [{"CPU": 1}, {"ddfg_actor_node": 0}, {"ddfg_actor_node": -1}, {"x": "one"}, {"x": True}],
)
def test_bad_actor_resources_are_named(resources):
    with pytest.raises(C.ConfigError, match="run.actor_resources"):
        C.load_config(None, {"run": {"actor_resources": resources}})


def test_actor_resources_from_a_key_value_override():
    cfg = C.load_config(None, ["run.actor_resources={ddfg_actor_node: 1}"])
    assert cfg.run.actor_resources == {"ddfg_actor_node": 1}
    assert C.Config().run.actor_resources == {}  # the default: CPU only, as before
