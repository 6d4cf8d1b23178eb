"""Replace one marked section of a Markdown file, keeping the rest (where the notebook's
tools and runners write their tables)."""

from __future__ import annotations

from pathlib import Path


def replace_section(path: Path, begin: str, end: str, text: str, title: str = "") -> None:
    """Put ``text`` between the ``begin`` and ``end`` marker lines of ``path`` (appended,
    markers and all, when they are missing; the file is made with ``title`` if absent)."""
    doc = path.read_text() if path.exists() else f"{title}\n\n{begin}\n{end}\n"
    if begin not in doc:
        doc += f"\n{begin}\n{end}\n"
    head, rest = doc.split(begin, 1)
    tail = rest.split(end, 1)[1] if end in rest else ""
    path.write_text(f"{head}{begin}\n{text}\n{end}{tail}")
