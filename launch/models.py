"""Shipped models: a run's checkpoint as a model with its model card, and the card's check.

    ddfg export --checkpoint RUN/checkpoints/latest.pt --out models/NAME.pt

A model is the checkpoint as the run left it (weights, optimiser state and config; never
a Q replay), so ``ddfg eval`` and ``ddfg render`` read it as they read any checkpoint. Its
card, ``models/NAME.md``, opens with a YAML block (what ``card`` reads back) then says the
same in words: the command that trained it, seed, env rules, budget, date, and a greedy
evaluation of 100 episodes under both evaluation rules (``eval.graph=sample``, ours, and
``eval.graph=topk``, the paper's code's) with the 95% interval of the mean and the
interval a fresh 20-episode evaluation falls in (``check_20``: what the tests hold it to).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import math
import os
import shlex
from pathlib import Path

import yaml

RULES = ("sample", "topk")
REPLAY_KEYS = ("q_buffer", "graph_buffer")  # the learner state's episodes, not the model
Z95 = 1.96  # the normal approximation: 100 episodes
# keys of a stored config that say where and how a run ran, not what it trained
_PLACE = ("run.dir", "run.id", "run.progress", "run.actor_resources", "transport.")
_PLACE += ("metrics.", "checkpoint.", "logging.")


def evaluate(path: str | Path, episodes: int, graph: str) -> dict:
    """Greedy evaluation of a checkpoint, as ``ddfg eval --episodes N eval.graph=G``:
    the env seeded by the checkpoint's run seed, each env's first episode."""
    from ddfg.envs.registry import make_batch_env
    from ddfg.rollout import evaluate_policy
    from launch.local import EVAL_SEED_OFFSET
    from learner import checkpoint as ckpt

    _, cfg, algo = ckpt.load_algo(path, {"eval": {"graph": graph}})
    env = make_batch_env(cfg.env, episodes, cfg.run.seed + EVAL_SEED_OFFSET)
    return evaluate_policy(env, algo.make_policy(), episodes, seed=cfg.run.seed)


def intervals(mean: float, std: float, n: int, check_n: int = 20) -> dict:
    """The 95% interval of an n-episode mean, and the one a fresh ``check_n``-episode mean
    falls in (its difference from this mean has variance std^2 (1/check_n + 1/n))."""
    half = Z95 * std / math.sqrt(n)
    check = Z95 * std * math.sqrt(1 / check_n + 1 / n)

    # rounded outward: a model that always scores 1.9987 must lie inside its own interval
    def out(c: float, d: float) -> list[float]:
        return [math.floor(round((c - d) * 100, 6)) / 100, math.ceil(round((c + d) * 100, 6)) / 100]

    return {"ci95": out(mean, half), f"check_{check_n}": out(mean, check)}


def wilson(p: float, n: int) -> list[float]:
    """The 95% Wilson interval of a rate p seen in n trials (sane at 0 and 1, where the
    normal approximation collapses to a point)."""
    z2 = Z95**2
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return [round(max(0.0, centre - half), 3), round(min(1.0, centre + half), 3)]


def training_command(stored: dict) -> str:
    """``ddfg train`` with the keys where the run's config differs from the default."""
    from ddfg import config as C

    default = C.load_config(
        None, [f"env.name={stored['env']['name']}", f"algo.name={stored['algo']['name']}"]
    )
    base = C.stored_dict(default)
    keys = [k for k in C.config_diff(base, stored) if not k.startswith(_PLACE)]
    args = []
    for k in keys:
        sec, name = k.split(".", 1)
        v = stored[sec][name]
        args.append(f"{k}={v if isinstance(v, str) else json.dumps(v)}")  # YAML reads JSON
    if stored["algo"]["name"] != "ddfg":
        args.insert(0, f"algo.name={stored['algo']['name']}")
    if stored["env"]["name"] != "hopp":
        args.append(f"env.name={stored['env']['name']}")  # (sorted below)
    return " ".join(["ddfg train", *(shlex.quote(a) for a in sorted(set(args)))])


def rules_of(env: dict) -> str:
    """HO-PP's rule set in the results' words (stated: the paper's text; the code's)."""
    if env.get("name") not in ("hopp", "pp"):
        return "-"
    codes = env.get("catch_neighbourhood") == 4 and env.get("mask_occupied") is False
    return "the code's" if codes else "stated"


def export(
    checkpoint: str | Path,
    out: str | Path,
    *,
    episodes: int = 100,
    command: str | None = None,
    note: str = "",
) -> Path:
    """Write ``checkpoint`` without its replay (the Q replay a run may keep in it and the
    graph policy's on-policy episodes) to ``out`` (NAME.pt), evaluate that file and write
    its card NAME.md beside it."""
    from learner import checkpoint as ckpt

    src, out = Path(checkpoint), Path(out)
    if out.exists():
        raise ValueError(f"{out} exists: a shipped model is never overwritten silently")
    state = ckpt.load(src)
    state.pop(ckpt.DIGEST, None)
    for buffer in REPLAY_KEYS:  # a model ships weights, optimiser state and config
        state["learner"].pop(buffer, None)
    out.parent.mkdir(parents=True, exist_ok=True)
    model = out.with_name(f".{out.name}.export")
    ckpt.save_atomic(state, model)
    try:
        return _export(state, src, model, out, episodes, command, note)
    finally:
        model.unlink(missing_ok=True)


def _export(state, src: Path, model: Path, out: Path, episodes, command, note) -> Path:
    from ddfg import config as C
    from ddfg.analysis.compare import last_share_mean, run_curve

    stored = C.with_defaults(state["config"])  # (keys newer than the run: as it ran)
    counters = state["learner"]["counters"]
    evals = {}
    for rule in RULES:
        res = evaluate(model, episodes, rule)
        m, s = res["test_return_mean"], res["test_return_std"]
        evals[rule] = {"episodes": episodes, "mean": round(m, 2), "std": round(s, 2)}
        evals[rule].update(intervals(m, s, episodes))
        if res.get("test_battle_won_mean") is not None:  # a battle env: its win rate too
            w = float(res["test_battle_won_mean"])
            evals[rule]["win_rate"] = round(w, 3)
            evals[rule]["win_rate_ci95"] = wilson(w, episodes)
    run_dir = src.parent.parent
    trained = trained_wins = None
    if (run_dir / "metrics.jsonl").exists():
        trained = round(last_share_mean(run_curve(run_dir)), 2)
        wins = run_curve(run_dir, "test_battle_won_mean")
        trained_wins = round(last_share_mean(wins), 3) if wins else None
    card = {
        "model": out.stem,
        "file": out.name,
        "sha256": hashlib.sha256(model.read_bytes()).hexdigest(),
        "algo": stored["algo"]["name"],
        "env": stored["env"]["name"],
        "rules": rules_of(stored["env"]),
        "penalty": stored["env"].get("penalty"),
        "time_penalty": stored["env"].get("time_penalty"),
        "seed": stored["run"]["seed"],
        "env_steps": int(counters["env_steps"]),
        "updates": int(counters["updates"]),
        "date": dt.datetime.fromtimestamp(src.stat().st_mtime, dt.timezone.utc).date().isoformat(),
        "command": command or training_command(stored),
        "training_last_5pct": trained,
        **({"training_last_5pct_win_rate": trained_wins} if trained_wins is not None else {}),
        **({"map": _map(stored)} if _map(stored) else {}),
        "evaluation": evals,
    }
    text = render_card(card, note)
    # the model and its card appear together, once everything above has worked
    os.replace(model, out)
    out.with_suffix(".md").write_text(text)
    return out


def _map(stored: dict) -> str | None:
    return (stored["env"].get("kwargs") or {}).get("map_name")


def _where(card: dict) -> str:
    if card["env"] in ("hopp", "pp"):
        name = "HO-Predator-Prey" if card["env"] == "hopp" else "predator-prey"
        return f"{name} ({card['rules']} rules), p = {card['penalty']}, r = {card['time_penalty']}"
    return f"{card['env'].upper()} {card.get('map') or ''}".rstrip()


def render_card(card: dict, note: str = "") -> str:
    ev = card["evaluation"]
    battle = any("win_rate" in e for e in ev.values())
    lines = [
        "---",
        yaml.safe_dump(card, sort_keys=False, default_flow_style=None).strip(),
        "---",
        "",
        f"# {card['model']}",
        "",
        f"{card['algo'].upper()} on {_where(card)}, seed {card['seed']}, trained to "
        f"{card['env_steps']:,} env steps ({card['date']}) by:",
        "",
        f"    {card['command']}",
        "",
        f"Its run's statistic (mean greedy return over the last 5% of its training "
        f"evaluations): {card['training_last_5pct']}"
        + (
            f"; win rate {card['training_last_5pct_win_rate']}."
            if card.get("training_last_5pct_win_rate") is not None
            else "."
        ),
        "",
        "Greedy evaluation of this file, each env's first episode "
        f"(`ddfg eval --checkpoint models/{card['file']} --episodes N eval.graph=RULE`):",
        "",
        "| eval.graph | episodes | mean | std | 95% interval of the mean | a 20-episode mean |"
        + (" win rate (95% interval) |" if battle else ""),
        "|---|---|---|---|---|---|" + ("---|" if battle else ""),
    ]
    for rule, e in ev.items():
        what = "sample (ours)" if rule == "sample" else f"{rule} (the paper's code)"
        wins = ""
        if battle:
            lo, hi = e["win_rate_ci95"]
            wins = f" {e['win_rate']} ({lo} .. {hi}) |"
        lines.append(
            f"| {what} | {e['episodes']} | {e['mean']} | {e['std']} | "
            f"{e['ci95'][0]} .. {e['ci95'][1]} | {e['check_20'][0]} .. {e['check_20'][1]} |" + wins
        )
    if len({(e["mean"], e["std"]) for e in ev.values()}) == 1:
        lines += [
            "",
            f"(The rules agree: {card['algo'].upper()}'s graph does not come from a graph policy.)",
        ]
    lines += [
        "",
        "The last column is where `--episodes 20` lands 95% of the time (the tests hold "
        "each model to it). One seed: an anecdote about the method, a fact about this file.",
    ]
    if note:
        lines += ["", note]
    return "\n".join(lines) + "\n"


def card(path: str | Path) -> dict:
    """A model card's YAML block (``models/NAME.md``)."""
    text = Path(path).read_text()
    if not text.startswith("---\n"):
        raise ValueError(f"{path}: a model card opens with a --- YAML block")
    return yaml.safe_load(text.split("---\n", 2)[1])
