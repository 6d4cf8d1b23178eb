"""The launcher's live progress line and the summary a run ends with (every mode).

The learner reports a small dict about once a second (``LearnerService.progress_report``:
env steps, last test return, actors alive, policy lag); ``ProgressLine`` shows it on stderr as one
tqdm bar on a terminal, or as a plain line every ``every_s`` when stderr is a file or a
pipe (logs stay readable). ``run_summary`` reads the run's ``metrics.jsonl`` at the end.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path


def fmt_duration(s: float) -> str:
    if not math.isfinite(s) or s < 0:
        return "?"
    s = int(round(s))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class ProgressLine:
    """``update(p)`` with ``p``: ``env_steps`` and optionally ``test_return``,
    ``actors_alive``, ``policy_lag`` (versions, median of recent episodes)."""

    def __init__(
        self,
        total: int,
        *,
        initial: int = 0,
        desc: str = "",
        actors: int = 0,
        stream=None,
        every_s: float = 30.0,
        tty: bool | None = None,
    ):
        self.total, self.initial, self.desc, self.actors = total, initial, desc, actors
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.every_s = every_s
        self.t0 = self._t_last = time.monotonic()
        self.steps = self._steps_last = initial
        self.rate = 0.0
        self.last: dict = {}
        self._printed_at, self._printed_steps = -math.inf, None
        self.bar = None
        if self.tty:
            from tqdm import tqdm

            self.bar = tqdm(
                total=total,
                initial=initial,
                unit="step",
                dynamic_ncols=True,
                desc=desc,
                file=self.stream,
                smoothing=0.1,
            )

    def update(self, p: dict) -> None:
        now = time.monotonic()
        steps = int(p.get("env_steps", self.steps))
        self.last.update({k: v for k, v in p.items() if v is not None})
        if now - self._t_last >= 5.0 or self.rate == 0.0:  # a rate over >= 5 s windows
            dt = now - self._t_last
            if dt > 0 and steps > self._steps_last:
                self.rate = (steps - self._steps_last) / dt
                self._t_last, self._steps_last = now, steps
        if self.bar is not None:
            if steps > self.steps:
                self.bar.update(steps - self.steps)
            self.bar.set_postfix_str(self._postfix(), refresh=True)
        elif now - self._printed_at >= self.every_s:
            self._printed_at, self._printed_steps = now, steps
            print(self.line(steps), file=self.stream, flush=True)
        self.steps = max(self.steps, steps)

    def _postfix(self) -> str:
        parts = []
        tr = self.last.get("test_return")
        parts.append(f"test {tr:.1f}" if tr is not None else "test -")
        if "actors_alive" in self.last:
            parts.append(f"actors {self.last['actors_alive']}/{self.actors}")
        if "policy_lag" in self.last:
            parts.append(f"lag {self.last['policy_lag']:g}")
        return ", ".join(parts)

    def line(self, steps: int | None = None) -> str:
        steps = self.steps if steps is None else steps
        pct = 100.0 * steps / max(self.total, 1)
        eta = (self.total - steps) / self.rate if self.rate > 0 else math.inf
        return (
            f"{self.desc}: {steps:,}/{self.total:,} env steps ({pct:.1f}%), "
            f"{self.rate:.0f} steps/s, {self._postfix()}, "
            f"elapsed {fmt_duration(time.monotonic() - self.t0)}, ETA {fmt_duration(eta)}"
        )

    def close(self) -> None:
        """Close the bar; a plain log ends with the final count."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        elif self._printed_steps not in (None, self.steps):
            self._printed_steps = self.steps
            print(self.line(), file=self.stream, flush=True)


def run_summary(run_dir: str | Path) -> str:
    """Run dir, env steps, wall time, final and best test return, where the curve and the
    checkpoint are: from the run's metrics.jsonl (what any mode leaves)."""
    from ddfg.records import read_jsonl

    run_dir = Path(run_dir)
    path = run_dir / "metrics.jsonl"
    lines = read_jsonl(path) if path.exists() else []
    steps = max((int(r.get("env_steps", 0)) for r in lines), default=0)
    wall = max((float(r.get("wall_time", 0.0)) for r in lines), default=0.0)
    evals = [
        (int(r["env_steps"]), float(r["test_return_mean"]))
        for r in lines
        if "test_return_mean" in r
    ]
    out = [f"run {run_dir}: {steps:,} env steps in {fmt_duration(wall)}"]
    if evals:
        best = max(evals, key=lambda e: e[1])
        out.append(
            f"  test return: final {evals[-1][1]:.1f} (at {evals[-1][0]:,}), "
            f"best {best[1]:.1f} (at {best[0]:,}), {len(evals)} evaluations"
        )
    else:
        out.append("  test return: no evaluation yet")
    curve, ckpt = run_dir / "learning_curve.png", run_dir / "checkpoints" / "latest.pt"
    out.append(f"  curve {curve}{'' if curve.exists() else ' (not written)'}")
    out.append(f"  checkpoint {ckpt}{'' if ckpt.exists() else ' (not written)'}")
    return "\n".join(out)
