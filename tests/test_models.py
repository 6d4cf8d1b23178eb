"""Shipped models (``models/``): each loads from a fresh clone, its greedy return over 20
episodes lands in its card's interval, it renders; ``ddfg export`` makes such a card."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from ddfg import config as C
from launch.local import train_local
from launch.models import REPLAY_KEYS, RULES, card, evaluate, export, wilson
from learner import checkpoint as ckpt
from tests.algos.helpers import LOCAL_HOPP

MODELS = Path(__file__).resolve().parents[1] / "models"
CARDS = sorted(p for p in MODELS.glob("*.md") if p.name != "README.md")


def test_the_shipped_models_are_the_ones_the_readme_promises():
    hopp = {card(p)["algo"] for p in CARDS if card(p)["env"] == "hopp"}
    assert {"ddfg", "dcg"} <= hopp, hopp  # the default DDFG and the best baseline
    for p in CARDS:
        c = card(p)
        if c["env"] == "hopp":
            assert c["penalty"] == -1.0, p
        else:  # a battle env's model: its map and win rate on the card
            assert c["env"] == "smax" and c["map"] and "win_rate" in c["evaluation"]["sample"], p
        assert f"models/{c['file']}" in (MODELS / "README.md").read_text(), p
        assert f"models/{c['file']}" in (MODELS.parent / "README.md").read_text(), p


@pytest.mark.parametrize("path", CARDS, ids=[p.stem for p in CARDS])
def test_each_shipped_model_evaluates_inside_its_card(path):
    c = card(path)
    model = path.with_name(c["file"])
    data = model.read_bytes()
    assert len(data) < 5e6, f"{model}: {len(data)} bytes"
    assert hashlib.sha256(data).hexdigest() == c["sha256"], (
        f"{model} is not the file its card describes"
    )
    state = ckpt.load(model)  # its own digest checks out too
    assert not set(REPLAY_KEYS) & set(state["learner"]), model  # weights, not episodes
    assert state["learner"]["counters"]["env_steps"] == c["env_steps"]
    for rule in RULES:
        got = evaluate(model, 20, rule)["test_return_mean"]
        lo, hi = c["evaluation"][rule]["check_20"]
        assert lo <= got <= hi, (rule, got, (lo, hi))


def test_a_shipped_model_renders(tmp_path):
    model = MODELS / card(CARDS[0])["file"]
    out = tmp_path / "ep.gif"
    cmd = [sys.executable, "-m", "launch.cli", "render", "--checkpoint", str(model)]
    p = subprocess.run(
        [*cmd, "--out", str(out), "--frames", "3"], capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0, p.stderr[-2000:]
    assert Image.open(out).n_frames == 3


def test_export_writes_a_card_its_model_meets(tmp_path):
    run = tmp_path / "run"
    extra = [f"run.dir={run}", "run.total_env_steps=300", "algo.n_factors=2"]
    extra += ["checkpoint.keep_q_buffer=true"]  # the run's checkpoint holds its episodes
    train_local(C.load_config(None, [*LOCAL_HOPP, *extra]))
    # a checkpoint from before a key existed (run.actor_resources) exports as it ran
    state = ckpt.load(run / "checkpoints" / "latest.pt")
    del state["config"]["run"]["actor_resources"]
    ckpt.save_atomic(state, run / "checkpoints" / "latest.pt")
    out = export(run / "checkpoints" / "latest.pt", tmp_path / "models" / "tiny.pt", episodes=8)
    c = card(out.with_suffix(".md"))
    # the model is the checkpoint without its replay and on-policy episodes, digest intact
    assert "q_buffer" in state["learner"]  # (a uniform graph keeps no on-policy episodes)
    shipped = ckpt.load(out)["learner"]
    assert (
        not set(REPLAY_KEYS) & set(shipped) and shipped["counters"] == state["learner"]["counters"]
    )
    assert hashlib.sha256(out.read_bytes()).hexdigest() == c["sha256"]
    assert sorted(p.name for p in out.parent.iterdir()) == ["tiny.md", "tiny.pt"]
    assert c["model"] == "tiny" and c["rules"] == "stated" and c["env_steps"] >= 300
    # the command that trained it: the keys where its config is not the default
    assert c["command"].startswith("ddfg train ")
    assert "algo.n_factors=2" in c["command"].split() and "run.dir" not in c["command"]
    for rule in RULES:
        e = c["evaluation"][rule]
        again = evaluate(out, 8, rule)
        assert e["mean"] == pytest.approx(again["test_return_mean"], abs=0.005)
        assert e["ci95"][0] <= e["mean"] <= e["ci95"][1]
        assert e["check_20"][0] <= e["ci95"][0] and e["ci95"][1] <= e["check_20"][1]
    with pytest.raises(ValueError, match="never overwritten"):
        export(run / "checkpoints" / "latest.pt", out, episodes=8)


def test_a_win_rate_interval_is_wilsons():
    """At 0 of 20 wins the normal approximation is the point 0; Wilson's interval is not."""
    assert wilson(0.0, 20) == [0.0, 0.161]
    assert wilson(1.0, 20) == [0.839, 1.0]
    lo, hi = wilson(0.5, 100)
    assert lo == pytest.approx(0.404, abs=1e-3) and hi == pytest.approx(0.596, abs=1e-3)
