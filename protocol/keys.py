"""The Zenoh key expressions of a run (DESIGN.md "Wire protocol"), defined once.

``ddfg/{run}/episodes/{actor}``, ``ddfg/{run}/weights``, ``ddfg/{run}/weights/latest``,
``ddfg/{run}/alive/{role}/{id}``, ``ddfg/{run}/stats/{actor}``, ``ddfg/{run}/control``,
``ddfg/{run}/status``. Run ids, roles and ids must be single key chunks: non-empty, without
``/ * $ ? #`` and not starting with ``@`` (Zenoh's verbatim chunks).
"""

from __future__ import annotations

PREFIX = "ddfg"
_FORBIDDEN = set("/*$?#")


def chunk(value: object, what: str = "key chunk") -> str:
    """``value`` as one literal key chunk; ValueError if it cannot be one."""
    s = str(value)
    if not s or _FORBIDDEN & set(s) or s.startswith("@") or s != s.strip():
        raise ValueError(
            f"{what} {s!r} is not a valid key chunk (non-empty, no "
            f"'/', '*', '$', '?', '#', no leading '@' or surrounding spaces)"
        )
    return s


def _base(run: str) -> str:
    return f"{PREFIX}/{chunk(run, 'run id')}"


def episodes(run: str, actor: int | str) -> str:
    return f"{_base(run)}/episodes/{chunk(actor, 'actor')}"


def episodes_all(run: str) -> str:
    return f"{_base(run)}/episodes/*"


def weights(run: str) -> str:
    return f"{_base(run)}/weights"


def weights_latest(run: str) -> str:
    return f"{_base(run)}/weights/latest"


def alive(run: str, role: str, id: int | str) -> str:
    return f"{_base(run)}/alive/{chunk(role, 'role')}/{chunk(id, 'id')}"


def alive_all(run: str) -> str:
    return f"{_base(run)}/alive/**"


def stats(run: str, actor: int | str) -> str:
    return f"{_base(run)}/stats/{chunk(actor, 'actor')}"


def stats_all(run: str) -> str:
    return f"{_base(run)}/stats/*"


def control(run: str) -> str:
    return f"{_base(run)}/control"


def status(run: str) -> str:
    return f"{_base(run)}/status"


def parse_alive(key: str) -> tuple[str, str, str]:
    """``ddfg/{run}/alive/{role}/{id}`` -> (run, role, id); ValueError otherwise."""
    parts = key.split("/")
    if len(parts) != 5 or parts[0] != PREFIX or parts[2] != "alive":
        raise ValueError(f"not a liveliness key: {key!r}")
    return parts[1], parts[3], parts[4]


def parse_actor(key: str) -> str:
    """The actor chunk of an episodes or stats key (``ddfg/{run}/episodes/{actor}``)."""
    parts = key.split("/")
    if len(parts) != 4 or parts[0] != PREFIX or parts[2] not in ("episodes", "stats"):
        raise ValueError(f"not an episodes/stats key: {key!r}")
    return parts[3]
