"""Algorithm registry: ``@register("name", settings=S)`` on a class; ``build(cfg, spec)``
makes one.

A family is one module in this package plus one YAML under ``deploy/configs/algos/``:
its module is found by scanning the package (no import list to keep), and its settings
dataclass (a subclass of ``ddfg.settings.AlgoConfig``, the settings every family reads) is
what ``cfg.algo`` becomes when ``algo.name`` picks it. Service code (actors, learner) only
calls ``build`` (actors: ``acting_policy``) and the ``Algorithm``/``Policy`` interfaces
in ``ddfg.algos.base``; it never names an algorithm.
"""

from __future__ import annotations

import importlib
import pkgutil

from ddfg.algos.base import Algorithm, Policy
from ddfg.settings import AlgoConfig

_REGISTRY: dict[str, type[Algorithm]] = {}


def register(name: str, settings: type[AlgoConfig] = AlgoConfig):
    """Class decorator: the family ``name`` with its settings dataclass."""
    if not (isinstance(settings, type) and issubclass(settings, AlgoConfig)):
        raise TypeError(f"algorithm {name!r}: settings must subclass ddfg.settings.AlgoConfig")

    def deco(cls):
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"algorithm {name!r} registered twice")
        _REGISTRY[name] = cls
        cls.name = name
        cls.settings = settings
        return cls

    return deco


def known() -> list[str]:
    _load()
    return sorted(_REGISTRY)


def get(name: str) -> type[Algorithm]:
    _load()
    if name not in _REGISTRY:
        raise ValueError(f"unknown algo.name {name!r}; known: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name]


def settings_of(name: str) -> type[AlgoConfig]:
    """The settings dataclass of family ``name`` (``ValueError`` naming the known ones)."""
    return get(name).settings


def build(cfg, spec) -> Algorithm:
    return get(cfg.algo.name)(cfg, spec)


def acting_policy(cfg, spec) -> Policy:
    """Only the acting network of ``cfg.algo.name``'s family (``Algorithm.acting_policy``):
    what actors run, without building the learner's side."""
    return get(cfg.algo.name).acting_policy(cfg, spec)


def _load() -> None:
    # Every module of this package (and of whatever else is on its __path__) is imported
    # once, so a family registers by existing; import order never matters.
    for mod in pkgutil.iter_modules(__path__):
        if not mod.name.startswith("_"):
            importlib.import_module(f"{__name__}.{mod.name}")


__all__ = [
    "Algorithm",
    "Policy",
    "acting_policy",
    "build",
    "get",
    "known",
    "register",
    "settings_of",
]
