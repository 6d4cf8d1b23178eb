"""A new family is one module plus one YAML: found by the registry without an import list,
its settings owned by it (typed, validated, named in errors), trained through the service."""

from __future__ import annotations

import shutil
import sys
import textwrap

import pytest

import ddfg.algos as algos
from ddfg import config as C
from tests.algos.helpers import train_tiny_hopp

TOY_MODULE = '''
from dataclasses import dataclass

from ddfg.algos import register
from ddfg.algos.mixing import VDN
from ddfg.config import AlgoConfig


@dataclass
class ToySettings(AlgoConfig):
    toy_scale: float = 1.0

    def validate(self):
        super().validate()
        self.need(self.toy_scale > 0, "toy_scale", "must be > 0")


@register("toy", settings=ToySettings)
class Toy(VDN):
    """VDN with its Q_tot scaled by a setting of its own."""

    def mix(self, s):
        return self.cfg.algo.toy_scale * s.q_taken.sum(-1)

    def loss(self, s):
        return self.td_loss(s, self.mix(s), self.cfg.algo.toy_scale * s.q_target_greedy.sum(-1))
'''

TOY_YAML = """
algo:
  name: toy
  toy_scale: 0.5
  lr_q: 0.0007
"""


@pytest.fixture
def toy_family(tmp_path, monkeypatch):
    """Drop the two files in (a folder on ddfg.algos' path, a copy of deploy/configs)."""
    pkg = tmp_path / "families"
    pkg.mkdir()
    (pkg / "toy.py").write_text(textwrap.dedent(TOY_MODULE))
    configs = tmp_path / "configs"
    shutil.copytree(C.CONFIG_DIR, configs)
    (configs / "algos" / "toy.yaml").write_text(TOY_YAML)
    monkeypatch.setattr(algos, "__path__", [*algos.__path__, str(pkg)])
    monkeypatch.setattr(algos, "_REGISTRY", dict(algos._REGISTRY))
    monkeypatch.setattr(C, "CONFIG_DIR", configs)
    yield
    sys.modules.pop("ddfg.algos.toy", None)
    if hasattr(algos, "toy"):
        delattr(algos, "toy")


def test_a_toy_family_is_one_module_plus_one_yaml(toy_family, tmp_path):
    assert "toy" in algos.known()
    cfg = C.load_config(None, ["algo.name=toy"])
    assert type(cfg.algo).__name__ == "ToySettings"
    assert cfg.algo.toy_scale == 0.5 and cfg.algo.lr_q == 7e-4  # its YAML over default.yaml
    assert "graph_policy" not in C.stored_dict(cfg)["algo"]  # no other family's settings
    assert C.load_config(None, ["algo.name=toy", "algo.toy_scale=2"]).algo.toy_scale == 2.0
    with pytest.raises(C.ConfigError, match=r"algo\.toy_scale=-1\.0: must be > 0"):
        C.load_config(None, ["algo.name=toy", "algo.toy_scale=-1"])
    with pytest.raises(C.ConfigError, match=r"algo\.toy_scale belongs to toy; algo\.name=ddfg"):
        C.load_config(None, ["algo.toy_scale=2"])
    with pytest.raises(C.ConfigError, match=r"algo\.max_order belongs to ddfg; algo\.name=toy"):
        C.load_config(None, ["algo.name=toy", "algo.max_order=2"])
    lines = train_tiny_hopp(tmp_path / "run", "toy", "algo.toy_scale=2")
    assert lines[-1]["updates"] > 0


def test_settings_must_come_from_the_common_base():
    with pytest.raises(TypeError, match="subclass ddfg.settings.AlgoConfig"):
        algos.register("bad", settings=dict)


@pytest.mark.parametrize("name", ["ddfg", "qmix", "dcg", "rmappo", "maddpg"])
def test_a_loaded_checkpoint_keeps_the_configs_learning_rates(name):
    """Resuming (or branching) with a new ``algo.lr_*``: the optimisers take their moments
    from the checkpoint but train at the config's rates, not the checkpoint's."""
    import torch

    from tests.algos.helpers import TINY, tiny_batch

    extra = ["algo.graph_policy=learned", "algo.n_factors=3"] if name == "ddfg" else []
    cfg = C.load_config(None, [*TINY, f"algo.name={name}", *extra])
    torch.manual_seed(0)
    old, batch = tiny_batch(cfg, store_logp=True)
    old.update(batch)
    if old.uses_graph_buffer:
        old.graph_update(batch)

    def optimisers(algo):
        return {k: v for k, v in vars(algo).items() if isinstance(v, torch.optim.Optimizer)}

    assert optimisers(old)
    for opt in optimisers(old).values():  # the checkpoint was trained at other rates
        for group in opt.param_groups:
            group["lr"] = 0.123
    state = old.state_dict()
    new = algos.build(cfg, old.spec)
    configured = {k: [g["lr"] for g in o.param_groups] for k, o in optimisers(new).items()}
    new.load_state_dict(state)
    for k, opt in optimisers(new).items():
        assert [g["lr"] for g in opt.param_groups] == configured[k] != [0.123]
        moments = [s["exp_avg"] for s in opt.state.values()]
        assert moments and all(m.abs().sum() > 0 for m in moments[:1])  # Adam state restored
