"""The 30-minute soak: ``run.mode=processes`` with 4 actors on the default config, sampling
the learner's RSS, its ingest queue and its pending episodes every 30 s (``bench_service``
does the work). It trains in ``runs/hopp-2m`` (new, or resumed from its checkpoint), so the
soak is also the first stretch of the full 2M-step run (``docs/results.md``).

Not part of a plain ``make bench``: ``python -m bench.run_all --only bench_soak``.
"""

from __future__ import annotations

from pathlib import Path

from bench.common import relay, run_child

SOAK_S = 1800.0
RUN_DIR = Path(__file__).resolve().parent.parent / "runs" / "hopp-2m"
TIMEOUT_S = SOAK_S + 600


def run(report) -> None:
    relay(
        run_child(
            "bench.bench_service",
            ["--soak", str(SOAK_S), "--warmup", "60", "--run-dir", str(RUN_DIR)],
            timeout=TIMEOUT_S - 60,
        ),
        report,
    )
