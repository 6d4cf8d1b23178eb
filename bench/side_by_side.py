"""Bench modules run side by side on a baseline revision and on the working tree.

``python -m bench.run_all --baseline REV [--rounds R] [--only NAME ...]`` (``make bench
BASELINE=REV``): REV is checked out once as a git worktree (in the system temp dir, reused
by later runs), and each module's child (``python -m bench.run_all --child NAME``) runs R
times in each tree, alternating (base, new, new, base, ...) so that a drift of the machine's
speed hits both alike. Machines here vary by 20-30% from run to run, so only these same-run
ratios count. The figures both trees report are joined by name; each gets the median of its
rounds per tree and the ratio "how many times better the working tree is" (lower is better
for times and sizes, higher for rates). The section goes into docs/benchmarks.md between
markers, and a plain ``make bench`` keeps it.
"""

from __future__ import annotations

import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from bench.common import fmt, run_child

ROOT = Path(__file__).resolve().parent.parent
START, END = "<!-- side-by-side:start -->", "<!-- side-by-side:end -->"


def resolve(rev: str, root: Path = ROOT) -> str:
    """The full commit id of ``rev``; a clear error when git does not know it."""
    out = subprocess.run(
        ["git", "-C", str(root), "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
        capture_output=True,
        text=True,
    )
    if out.returncode != 0:
        raise SystemExit(f"--baseline {rev!r}: not a commit of {root}")
    return out.stdout.strip()


def worktree(sha: str, root: Path = ROOT) -> Path:
    """A detached worktree of ``sha`` (created once, then reused)."""
    path = Path(tempfile.gettempdir()) / f"ddfg-bench-{sha[:12]}"
    if (path / "bench" / "run_all.py").is_file():
        return path
    subprocess.run(["git", "-C", str(root), "worktree", "prune"], check=False)
    subprocess.run(
        ["git", "-C", str(root), "worktree", "add", "--detach", "--force", str(path), sha],
        check=True,
        capture_output=True,
    )
    return path


def lower_is_better(unit: str) -> bool:
    """Times and sizes: lower is better; rates (anything per second) and ratios: higher."""
    u = unit.strip().lower()
    if "/s" in u or u.startswith("x") or u in ("ratio", "speed-up"):
        return False
    return True


def better_ratio(base: float, new: float, unit: str) -> float | None:
    """How many times better ``new`` is than ``base`` (> 1: the working tree wins)."""
    if base <= 0 or new <= 0:
        return None
    return base / new if lower_is_better(unit) else new / base


def run_child_in(tree: Path, name: str, timeout: float) -> list[dict]:
    """``python -m bench.run_all --child NAME`` with ``tree``'s code; its records."""
    return run_child(
        "bench.run_all", ["--child", name], timeout=timeout, env={"PYTHONPATH": str(tree)}, cwd=tree
    )


def join(rounds: dict[str, list[list[dict]]]) -> list[dict]:
    """Per figure both trees report: medians over rounds and the ratio, in the new tree's
    order. ``rounds``: {"base": [records of round 1, ...], "new": [...]}."""

    def medians(runs):
        vals: dict[str, list[float]] = {}
        units: dict[str, str] = {}
        order: list[str] = []
        for recs in runs:
            for r in recs:
                if r["name"] not in vals:
                    vals[r["name"]], units[r["name"]] = [], r["unit"]
                    order.append(r["name"])
                vals[r["name"]].append(float(r["value"]))
        return {k: statistics.median(v) for k, v in vals.items()}, units, order

    base, _, _ = medians(rounds["base"])
    new, units, order = medians(rounds["new"])
    rows = []
    for name in order:
        if name in base:
            rows.append(
                {
                    "name": name,
                    "unit": units[name],
                    "base": base[name],
                    "new": new[name],
                    "better": better_ratio(base[name], new[name], units[name]),
                }
            )
    return rows


def run(
    names: list[str],
    rev: str,
    rounds: int,
    timeouts: dict[str, float],
    default_timeout: float,
    log=print,
    root: Path = ROOT,
) -> dict:
    """Each module ``rounds`` times per tree, alternating; the joined figures per module."""
    sha = resolve(rev, root)
    tree = worktree(sha, root)
    head = subprocess.run(
        ["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    dirty = bool(
        subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
        ).stdout.strip()
    )
    result = {
        "baseline": sha,
        "head": head + (" + uncommitted changes" if dirty else ""),
        "rounds": rounds,
        "modules": {},
        "date": time.strftime("%Y-%m-%d %H:%M %Z"),
    }
    for name in names:
        per = {"base": [], "new": []}
        walls = {"base": [], "new": []}
        errors = []
        for r in range(rounds):
            order = ("base", "new") if r % 2 == 0 else ("new", "base")
            for which in order:
                path = tree if which == "base" else root
                log(f"  [{name}] round {r + 1}/{rounds}: {which}")
                t = time.perf_counter()
                try:
                    per[which].append(run_child_in(path, name, timeouts.get(name, default_timeout)))
                except RuntimeError as e:
                    errors.append(f"{which}: {e}")
                walls[which].append(time.perf_counter() - t)
        result["modules"][name] = {
            "rows": join(per) if per["base"] and per["new"] else [],
            "errors": errors,
            "wall_s": {k: sum(v) for k, v in walls.items()},
        }
    return result


def render(res: dict, machine: dict) -> str:
    base = res["baseline"][:7]
    lines = [
        START,
        f"## Side by side with {base}",
        "",
        f"`python -m bench.run_all --baseline {base} --rounds {res['rounds']}` "
        f"(`make bench BASELINE={base}`), {res['date']}: each module ran "
        f"{res['rounds']} times on `{base}` and on the working tree (`{res['head']}`), "
        "alternating, in one run on one machine "
        f"({machine.get('cpu', '?')}, {machine.get('cores', '?')}). Medians over the "
        'rounds; "x better" is how many times better the working tree is (times: '
        f"{base} / new; rates: new / {base}).",
        "",
    ]
    for name, m in res["modules"].items():
        lines += [f"### {name}", ""]
        for e in m["errors"]:
            lines += [f"- failed: `{e.splitlines()[0]}`"]
        if m["rows"]:
            lines += [
                f"| figure | {base} | working tree | unit | x better |",
                "|---|---:|---:|---|---:|",
            ]
            for r in m["rows"]:
                ratio = "" if r["better"] is None else f"{r['better']:.2f}"
                lines.append(
                    f"| `{r['name']}` | {fmt(r['base'])} | {fmt(r['new'])} | "
                    f"{r['unit']} | {ratio} |"
                )
        lines.append("")
    lines.append(END)
    return "\n".join(lines)


def splice(doc: str, block: str) -> str:
    """``doc`` with its side-by-side block replaced by ``block`` (appended before the data
    comment when it has none)."""
    if START in doc and END in doc:
        a, b = doc.index(START), doc.index(END) + len(END)
        return doc[:a] + block + doc[b:]
    tag = "<!-- bench-data:"
    if tag in doc:
        i = doc.index(tag)
        return doc[:i] + block + "\n\n" + doc[i:]
    return doc.rstrip("\n") + "\n\n" + block + "\n"


def existing(doc: str) -> str | None:
    """The side-by-side block of ``doc``, or None."""
    if START in doc and END in doc:
        return doc[doc.index(START) : doc.index(END) + len(END)]
    return None
