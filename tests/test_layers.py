"""The house's layers: imports between our top-level packages only run downwards.

Every import statement counts, at module level or inside a function (a lazy import is
still a dependency)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# package -> the packages of ours it may import (besides itself)
ALLOWED = {
    "ddfg": {"protocol"},  # the episode schema (protocol.schema): the ground floor
    "protocol": set(),
    "actors": {"ddfg", "protocol"},
    "learner": {"ddfg", "protocol"},
    "launch": {"ddfg", "protocol", "actors", "learner"},
}


def imported_packages(path: Path) -> dict[str, int]:
    """Our top-level packages that ``path`` imports -> the first line that does."""
    out: dict[str, int] = {}
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        for name in names:
            top = name.split(".")[0]
            if top in ALLOWED:
                out.setdefault(top, node.lineno)
    return out


def test_imports_between_packages_only_run_downwards():
    bad = []
    for pkg, allowed in ALLOWED.items():
        files = sorted((ROOT / pkg).rglob("*.py"))
        assert files, pkg
        for f in files:
            for dep, line in imported_packages(f).items():
                if dep != pkg and dep not in allowed:
                    bad.append(f"{f.relative_to(ROOT)}:{line} imports {dep}")
    assert not bad, "imports that run up or across:\n" + "\n".join(bad)


def test_the_checker_sees_lazy_imports(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from learner.loop import LearnerLoop\n    import actors.service\n")
    assert imported_packages(f) == {"learner": 2, "actors": 3}
