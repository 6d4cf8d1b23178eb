"""The one-step three-agent relative-overgeneralisation game over every algorithm and seed.

The game (``env.name=matrix``, deploy/configs/envs/matrix.yaml): 3 agents, 2 actions; all
three picking 0 pays +5, one or two picking 0 pays -10 per such agent, nobody picking 0
pays 0 (the "safe" joint action). Each (algorithm, seed) trains 2,000 env steps in
``run.mode=local`` with the same schedule as the DDFG test; "found" means the greedy joint
action of the final networks is (0, 0, 0). Writes the table into docs/baselines.md between
the ``ro-table`` markers (the rest of the file is kept).

    python -m experiments.probes.ro_game                  # every algorithm, seeds 0..4
    python -m experiments.probes.ro_game --algos qmix vdn --seeds 0 1
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from ddfg import config as C
from ddfg.algos import known
from experiments.tools.doc_sections import replace_section
from launch.local import greedy_first_actions, train_local

ROOT = Path(__file__).resolve().parents[2]

COMMON = [
    "run.mode=local",
    "env.name=matrix",
    "run.total_env_steps=2000",
    "run.envs_per_actor=16",
    "eval.every_env_steps=1000",
    "eval.episodes=4",
    "replay.q_episodes=500",
    "run.progress=false",
    "algo.epsilon_anneal_steps=1500",
    "metrics.port=0",
]
# DDFG's own settings in the test (the other families do not read them)
VARIANTS = {
    "ddfg": ["algo.n_factors=2", "eval.graph=mode"],
    "ddfg (random graph)": [
        "algo.name=ddfg",
        "algo.graph_policy=random",
        "algo.n_factors=2",
        "eval.graph=mode",
    ],
}
DOC = ROOT / "docs" / "baselines.md"
BEGIN, END = "<!-- ro-table:begin -->", "<!-- ro-table:end -->"


def greedy_joint_action(run_dir: Path) -> tuple[int, ...]:
    return greedy_first_actions(run_dir / "checkpoints" / "latest.pt")


def one(name: str, seed: int, tmp: Path) -> dict:
    extra = VARIANTS.get(name, [f"algo.name={name}"])
    run_dir = tmp / f"{name.replace(' ', '_')}-{seed}"
    cfg = C.load_config(None, COMMON + extra + [f"run.seed={seed}", f"run.dir={run_dir}"])
    t = time.perf_counter()
    res = train_local(cfg)
    u = greedy_joint_action(run_dir)
    return {
        "algo": name,
        "seed": seed,
        "found": u == (0, 0, 0),
        "joint": u,
        "test_return": float(res["test_return_mean"]),
        "wall_s": round(time.perf_counter() - t, 1),
    }


def table(rows: list[dict]) -> str:
    by: dict[str, list[dict]] = {}
    for r in rows:
        by.setdefault(r["algo"], []).append(r)
    out = [
        "| algorithm | optimum (0,0,0) found | greedy joint actions | mean test return |"
        " wall s per run |",
        "|---|---|---|---|---|",
    ]
    for name, rs in by.items():
        found = sum(r["found"] for r in rs)
        joints = ", ".join("".join(map(str, r["joint"])) for r in rs)
        ret = sum(r["test_return"] for r in rs) / len(rs)
        wall = sum(r["wall_s"] for r in rs) / len(rs)
        out.append(f"| `{name}` | {found}/{len(rs)} | {joints} | {ret:.2f} | {wall:.0f} |")
    return "\n".join(out)


def write_doc(text: str) -> None:
    replace_section(DOC, BEGIN, END, text, title="# Baselines")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--algos", nargs="*")
    p.add_argument("--seeds", nargs="*", type=int, default=list(range(5)))
    p.add_argument("--no-write", action="store_true")
    p.add_argument("--json", help="also write the rows here")
    args = p.parse_args(argv)
    names = args.algos or [n if n != "ddfg" else "ddfg" for n in known()] + ["ddfg (random graph)"]
    rows = []
    with tempfile.TemporaryDirectory(prefix="ddfg-ro-") as tmp:
        for name in names:
            for seed in args.seeds:
                r = one(name, seed, Path(tmp))
                print(json.dumps(r), flush=True)
                rows.append(r)
    text = table(rows)
    print(text)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    if not args.no_write:
        write_doc(text)


if __name__ == "__main__":
    main()
