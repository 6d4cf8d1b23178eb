"""The user docs stay what a newcomer reads: a short README whose links resolve, and a
docs/ folder of documents and figures, not run artefacts (those live in experiments/)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README_MAX_BYTES = 12_000


def test_the_readme_is_short_and_starts_with_the_two_commands():
    text = (ROOT / "README.md").read_text()
    assert len(text.encode()) <= README_MAX_BYTES, len(text.encode())
    head = text[:600]
    assert "make run" in head and "make test" in head


def test_every_relative_link_of_the_user_docs_resolves():
    missing = []
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for target in re.findall(r"\]\(([^)#\s]+)", doc.read_text()):
            if "://" in target:
                continue
            if not (doc.parent / target).exists():
                missing.append(f"{doc.relative_to(ROOT)} -> {target}")
    assert not missing, missing


def test_docs_hold_no_run_artefacts():
    artefacts = [
        p.relative_to(ROOT).as_posix()
        for p in (ROOT / "docs").rglob("*")
        if p.is_file()
        and (p.suffix in (".jsonl", ".pt", ".gz") or p.name in ("config.yaml", "metrics.jsonl"))
    ]
    assert not artefacts, f"run artefacts belong in experiments/results/: {artefacts}"
