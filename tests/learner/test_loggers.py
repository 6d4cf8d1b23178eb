"""The loggers' own rules: W&B's mode, and each metrics key's TensorBoard/W&B tag."""

from __future__ import annotations

import pytest

from learner.loggers import scalars, tag, wandb_mode


def test_wandb_auto_mode_is_offline_without_a_key(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.netrc
    monkeypatch.setenv("NETRC", str(tmp_path / "netrc"))
    assert wandb_mode("auto") == "offline"
    monkeypatch.setenv("WANDB_API_KEY", "k" * 40)
    assert wandb_mode("auto") == "online"
    assert wandb_mode("offline") == "offline"  # an explicit mode is kept, key or not


def test_every_key_has_its_group():
    assert tag("test_return_mean") == "eval/test_return_mean"
    assert tag("factor_order_2") == "graph/factor_order_2"
    assert tag("rejected") == "service/rejected"
    assert tag("loss_q") == "train/loss_q"
    # the step itself, booleans and missing values are not scalars
    got = scalars({"env_steps": 5, "final": True, "loss_q": 0.5, "late_start": None})
    assert got == {"train/loss_q": 0.5}
