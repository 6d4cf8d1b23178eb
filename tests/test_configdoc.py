"""docs/configuration.md is what `python -m ddfg.configdoc` generates now: a setting added,
removed or redocumented without regenerating it fails here."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ddfg import algos
from ddfg.configdoc import field_docs, render
from ddfg.envs import registry

DOC = Path(__file__).resolve().parent.parent / "docs" / "configuration.md"


def test_the_configuration_doc_is_current():
    assert DOC.read_text() == render(), (
        "docs/configuration.md is stale: python -m ddfg.configdoc > docs/configuration.md"
    )


def test_every_key_of_every_family_and_env_is_in_it():
    text = render()
    classes = [algos.get(n).settings for n in algos.known()]
    classes += [registry.env_settings(n) for n in registry.known_envs()]
    for cls in classes:
        for f in dataclasses.fields(cls):
            if f.name != "section":
                assert f"| `{f.name}` |" in text, (cls.__name__, f.name)


def test_field_docs_reads_the_docstring_under_a_field_and_inherits():
    @dataclasses.dataclass
    class A:
        x: int = 1
        """The x."""
        y: int = 2

    @dataclasses.dataclass
    class B(A):
        z: str = ""
        """The z,
        on two lines."""

    assert field_docs(B) == {"x": "The x.", "z": "The z, on two lines."}
