"""The episode schema, written once: every field an episode carries from the actor's
recording buffer over the wire into replay, with its shape and dtype.

Derived from it: the ``Episode`` message (``protocol.messages``, its fields in this order),
the actor's ``EpisodeRecord`` (the same fields without the message header), the shapes and
dtypes ``validate_episode`` checks, the worker's recording buffers (``EpisodeSpec.allocate``)
and the replay's storage (``learner.replay``). One name per field end to end.

Array axes are named: T steps, "T+1" steps plus the final observation, N agents, A actions,
M factors, O obs dim, S state dim. The dtype "obs" / "state" is the env's (uint8 or float32).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

OBS_DTYPES = ("uint8", "float32")


@dataclass(frozen=True)
class Field:
    name: str
    wire: str
    """int | float | bool | array (``protocol.codec``)."""
    dims: tuple[str, ...] = ()
    dtype: str = ""
    binary: bool = False
    """An array whose values must be 0 or 1 (a mask)."""
    doc: str = ""


EPISODE_FIELDS: tuple[Field, ...] = (
    Field("actor_id", "int", doc="the actor that played it"),
    Field("incarnation", "int", doc="which start of that actor (a restart counts up)"),
    Field("seq", "int", doc="increases per (actor_id, incarnation)"),
    Field("weights_version", "int", doc="the weights that acted (at the episode's end)"),
    Field("seed", "int", doc="the actor's env seed"),
    Field("env_steps", "int", doc="T >= 1"),
    Field("obs", "array", ("T+1", "N", "O"), "obs"),
    Field("state", "array", ("T+1", "S"), "state"),
    Field("avail", "array", ("T+1", "N", "A"), "uint8", True, "1 = available"),
    Field("alive", "array", ("T+1", "N"), "uint8", True),
    Field("actions", "array", ("T", "N"), "int16"),
    Field("rewards", "array", ("T",), "float32"),
    Field("adjacency", "array", ("T+1", "N", "M"), "bool", doc="column j: factor j's agents"),
    Field("graph_logp", "array", ("T+1", "M"), "float32", doc="log-prob of each column"),
    Field("terminated", "bool", doc="ended by termination, not by the time limit"),
    Field("episode_return", "float", doc="the sum of the rewards"),
)
ARRAYS: tuple[Field, ...] = tuple(f for f in EPISODE_FIELDS if f.wire == "array")
ARRAY_NAMES: tuple[str, ...] = tuple(f.name for f in ARRAYS)
_PY = {"int": int, "float": float, "bool": bool, "array": np.ndarray}


def python_type(f: Field) -> type:
    return _PY[f.wire]


def describe() -> str:
    """The schema as docstring lines (``name: dtype [dims]: doc``)."""
    lines = []
    for f in EPISODE_FIELDS:
        kind = f"{f.dtype} [{', '.join(f.dims)}]" if f.wire == "array" else f.wire
        lines.append(f"    {f.name}: {kind}" + (f": {f.doc}" if f.doc else ""))
    return "\n".join(lines)


@dataclass(frozen=True)
class EpisodeSpec:
    """What an episode must look like: N agents, A actions, O obs dim, S state dim,
    M factors, obs/state dtype ("uint8" or "float32"), at most ``max_steps`` steps."""

    n_agents: int
    n_actions: int
    obs_dim: int
    state_dim: int
    n_factors: int
    obs_dtype: str
    state_dtype: str
    max_steps: int

    def __post_init__(self) -> None:
        for name in ("obs_dtype", "state_dtype"):
            dt = np.dtype(getattr(self, name)).name
            if dt not in OBS_DTYPES:
                raise ValueError(f"{name} must be one of {OBS_DTYPES}, not {dt}")
            object.__setattr__(self, name, dt)
        for name in ("n_agents", "n_actions", "obs_dim", "state_dim", "max_steps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1")
        if self.n_factors < 0:
            raise ValueError("n_factors must be >= 0")
        if self.n_actions > np.iinfo(np.int16).max:
            raise ValueError("n_actions must fit int16")

    @classmethod
    def of(cls, env_spec: Any, n_factors: int) -> EpisodeSpec:
        """From an env spec object (``ddfg.spec.EnvSpec`` or a batch env: ``episode_limit``
        = max_steps)."""
        max_steps = getattr(env_spec, "max_steps", None) or env_spec.episode_limit
        return cls(
            int(env_spec.n_agents),
            int(env_spec.n_actions),
            int(env_spec.obs_dim),
            int(env_spec.state_dim),
            int(n_factors),
            env_spec.obs_dtype,
            env_spec.state_dtype,
            int(max_steps),
        )

    def dtype(self, f: Field) -> str:
        return {"obs": self.obs_dtype, "state": self.state_dtype}.get(f.dtype, f.dtype)

    def shape(self, f: Field, T: int) -> tuple[int, ...]:
        sizes = {
            "T": T,
            "T+1": T + 1,
            "N": self.n_agents,
            "A": self.n_actions,
            "M": self.n_factors,
            "O": self.obs_dim,
            "S": self.state_dim,
        }
        return tuple(sizes[d] for d in f.dims)

    def shapes(self, T: int) -> dict[str, tuple[tuple[int, ...], str]]:
        """array name -> (shape, dtype name) of a T-step episode."""
        return {f.name: (self.shape(f, T), self.dtype(f)) for f in ARRAYS}

    def allocate(self, lead: tuple[int, ...], T: int | None = None) -> dict[str, np.ndarray]:
        """Zeroed arrays ``lead + shape`` for episodes of up to T (max_steps) steps: the
        worker's recording buffers (lead = (B,)) and the replay's storage (lead = (C,))."""
        T = self.max_steps if T is None else T
        return {n: np.zeros(lead + s, dtype=d) for n, (s, d) in self.shapes(T).items()}


def record_fields() -> list[tuple[str, type]]:
    """(name, type) of every episode field, for ``dataclasses.make_dataclass``."""
    return [(f.name, python_type(f)) for f in EPISODE_FIELDS]


EpisodeRecord = dataclasses.make_dataclass(
    "EpisodeRecord",
    record_fields(),
    namespace={
        "__module__": __name__,
        "__doc__": "One finished episode as the actor recorded it (no message header):\n"
        + describe(),
        "T": property(lambda self: self.env_steps),
    },
)
