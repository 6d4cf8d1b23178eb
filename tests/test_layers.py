"""The house's layers: imports between our top-level packages only run downwards, the
notebook (experiments/) stands above the product and nothing in the product reaches it, and
no modules of ours import each other in a circle.

Every import statement counts, at module level or inside a function (a lazy import is
still a dependency); only ``if TYPE_CHECKING:`` blocks, which never run, are left out."""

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
    # the notebook: not installed, may use the whole product; the product never imports it
    "experiments": {"ddfg", "protocol", "actors", "learner", "launch"},
}
PRODUCT = ("ddfg", "protocol", "actors", "learner", "launch")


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
        assert files or pkg == "experiments", pkg
        for f in files:
            for dep, line in imported_packages(f).items():
                if dep != pkg and dep not in allowed:
                    bad.append(f"{f.relative_to(ROOT)}:{line} imports {dep}")
    assert not bad, "imports that run up or across:\n" + "\n".join(bad)


def test_the_checker_sees_lazy_imports(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from learner.loop import LearnerLoop\n    import actors.service\n")
    assert imported_packages(f) == {"learner": 2, "actors": 3}


def test_the_product_never_patches_sys_path():
    """Product code imports by package name only; a ``sys.path`` edit hides a missing one."""
    bad = [
        f"{f.relative_to(ROOT)}"
        for pkg in PRODUCT
        for f in sorted((ROOT / pkg).rglob("*.py"))
        if "sys.path" in f.read_text()
    ]
    assert not bad, bad


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _runtime_nodes(tree: ast.AST):
    """Every node but those under ``if TYPE_CHECKING:``."""
    todo = [tree]
    while todo:
        node = todo.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                todo.extend(child.orelse)
                continue
            todo.append(child)


def module_imports(path: Path, modules: set[str]) -> set[str]:
    """The modules of ours (names in ``modules``) that ``path`` imports at run time:
    ``from a.b import c`` names ``a.b.c`` when that is a module, else ``a.b``."""
    out = set()
    for node in _runtime_nodes(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            targets = [
                f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules else node.module
                for a in node.names
            ]
        else:
            continue
        out.update(t for t in targets if t in modules)
    return out


def import_circles(files: list[Path], root: Path = ROOT) -> list[list[str]]:
    """Strongly connected groups of two or more modules (Tarjan), each sorted."""
    names = {_module_name(f, root): f for f in files}
    graph = {m: module_imports(f, set(names)) - {m} for m, f in names.items()}
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                out.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_modules_import_each_other_in_a_circle():
    files = [f for pkg in ALLOWED for f in sorted((ROOT / pkg).rglob("*.py"))]
    circles = import_circles(files)
    assert not circles, "modules in an import circle:\n" + "\n".join(map(str, circles))


def test_the_circle_finder_sees_a_lazy_circle_and_skips_type_checking(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from pkg import b\n")
    (pkg / "b.py").write_text("import pkg.c\n")
    (pkg / "c.py").write_text("from pkg.a import f\n")
    (pkg / "d.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import pkg.e\n"
    )
    (pkg / "e.py").write_text("import pkg.d\n")
    files = sorted(pkg.glob("*.py"))
    assert import_circles(files, tmp_path) == [["pkg.a", "pkg.b", "pkg.c"]]
