"""Learning curves from run directories' ``metrics.jsonl``: test return against env steps
and against wall time."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ddfg.records import read_jsonl  # noqa: E402


def eval_points(
    run_dir: str | Path, metric: str = "test_return_mean"
) -> tuple[list[int], list[float], list[float]]:
    """(env_steps, wall_time, metric) of every evaluation line of a run (``metric``: an
    evaluation key, e.g. ``test_battle_won_mean``)."""
    steps, walls, rets = [], [], []
    for rec in read_jsonl(Path(run_dir) / "metrics.jsonl"):
        if rec.get(metric) is not None:
            steps.append(rec["env_steps"])
            walls.append(rec["wall_time"])
            rets.append(rec[metric])
    return steps, walls, rets


def plot_runs(run_dirs, out: str | Path, title: str | None = None) -> Path:
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for d in run_dirs:
        steps, walls, rets = eval_points(d)
        label = Path(d).name
        ax1.plot(steps, rets, label=label)
        ax2.plot([w / 60 for w in walls], rets, label=label)
    ax1.set_xlabel("env steps")
    ax2.set_xlabel("wall time (min)")
    for ax in (ax1, ax2):
        ax.set_ylabel("mean greedy test return")
        ax.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
