"""Branch a stopped run: copy its dir (checkpoint, Q replay, metrics) under a new name and
set config keys in both the copy's config.yaml and its checkpoint, so that `--resume`
continues it under the new keys. Used for the arms of experiments/log.md that share a
prefix with an earlier run (e.g. a schedule that only differs after the branch point).

    python -m experiments.tools.branch_run runs/SRC runs/DST algo.td_over_weight_finish=1 ...

Only keys whose new value cannot have changed the run before its checkpoint make an
honest branch; the script cannot know that, the caller states it.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import yaml

from learner.checkpoint import load, save_atomic


def _set(tree: dict, dotted: str, value) -> None:
    *path, leaf = dotted.split(".")
    for part in path:
        tree = tree[part]
    tree[leaf] = value


def main(argv: list[str]) -> None:
    if len(argv) < 2:
        sys.exit(__doc__)
    src, dst = Path(argv[0]), Path(argv[1])
    if dst.exists():
        sys.exit(f"{dst} exists: branch into a new name")
    pairs = [a.split("=", 1) for a in argv[2:]]
    if any(len(p) != 2 for p in pairs):
        sys.exit("keys are key=value")
    sets = {k: yaml.safe_load(v) for k, v in pairs}
    sets["run.dir"] = str(dst.resolve())
    shutil.copytree(src, dst)
    cfg_path = dst / "config.yaml"
    cfg = yaml.safe_load(cfg_path.read_text())
    for k, v in sets.items():
        _set(cfg, k, v)
    cfg_path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    for ckpt in (dst / "checkpoints").glob("*.pt"):
        state = load(ckpt)
        for k, v in sets.items():
            _set(state["config"], k, v)
        save_atomic(state, ckpt)
    print(f"branched {src} -> {dst} with {sets}")


if __name__ == "__main__":
    main(sys.argv[1:])
