"""The launcher's progress line and end-of-run summary, on fake streams and run dirs."""

from __future__ import annotations

import io
import json

from launch.progress import ProgressLine, fmt_duration, run_summary


def test_plain_lines_are_throttled_and_carry_the_learner_stats():
    out = io.StringIO()
    line = ProgressLine(10_000, desc="ddfg/hopp r1", actors=2, stream=out, every_s=3600)
    line.update({"env_steps": 100, "actors_alive": 1, "test_return": None})
    line.update({"env_steps": 200, "actors_alive": 2, "test_return": -3.25, "policy_lag": 1})
    text = out.getvalue()
    assert text.count("\n") == 1, text  # the second update came within every_s
    assert text.startswith("ddfg/hopp r1: 100/10,000 env steps (1.0%)"), text
    assert "test -" in text and "actors 1/2" in text
    # the latest stats are kept for the next line
    assert "test -3.2" in line.line() and "actors 2/2" in line.line() and "lag 1" in line.line()


def test_a_terminal_gets_one_redrawn_bar():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    out = Tty()
    line = ProgressLine(1000, stream=out, actors=1)
    for s in (100, 300, 600):
        line.update({"env_steps": s, "test_return": 5.0, "actors_alive": 1, "policy_lag": 0})
    line.close()
    text = out.getvalue()
    assert "\r" in text and "600/1000" in text and "test 5.0" in text, text
    assert text.count("\n") <= 1, text


def test_summary_reads_final_and_best_returns(tmp_path):
    rows = [
        {"env_steps": 0, "wall_time": 1.0, "test_return_mean": -4.0},
        {"env_steps": 2000, "wall_time": 30.0, "test_return_mean": 12.5},
        {"env_steps": 4000, "wall_time": 3725.0, "test_return_mean": 7.0},
        {"env_steps": 4100, "wall_time": 3726.0, "final": True},
    ]
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    text = run_summary(tmp_path)
    assert f"run {tmp_path}: 4,100 env steps in 1:02:06" in text, text
    assert "final 7.0 (at 4,000), best 12.5 (at 2,000), 3 evaluations" in text, text
    assert "learning_curve.png (not written)" in text  # says so when an output is missing
    assert fmt_duration(float("inf")) == "?"
