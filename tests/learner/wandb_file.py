"""Reading an offline W&B run back from its ``run-ID.wandb`` file, with wandb's own
record type (``wandb.proto.wandb_internal_pb2.Record``).

The file is wandb's transaction log: a 7-byte header (``:W&B``, magic 0xBEE1, version 0),
then 32 KiB blocks of chunks, each ``crc32 (4) | length (2) | kind (1) | data``, where a
record is one FULL chunk or a FIRST, MIDDLE..., LAST run of them, and a block's tail too
short for a chunk header is padding. The crc is zlib's crc32 of the kind byte then the data.
"""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

BLOCK = 32 * 1024
HEADER = struct.Struct("<4sHB")
CHUNK = struct.Struct("<IHB")
FULL, FIRST, MIDDLE, LAST = 1, 2, 3, 4


def records(path: Path) -> list:
    """Every record of a ``.wandb`` file, in order (a bad checksum is an error)."""
    from wandb.proto import wandb_internal_pb2 as pb

    data = Path(path).read_bytes()
    ident, magic, version = HEADER.unpack_from(data, 0)
    assert (ident, magic, version) == (b":W&B", 0xBEE1, 0), (ident, magic, version)
    out, pos, parts = [], HEADER.size, []
    while pos + CHUNK.size <= len(data):
        room = BLOCK - pos % BLOCK
        if room < CHUNK.size:  # the block's padding
            pos += room
            continue
        crc, length, kind = CHUNK.unpack_from(data, pos)
        if length == 0 and kind == 0:  # zeros: the rest of a block not yet written
            pos += room
            continue
        body = data[pos + CHUNK.size : pos + CHUNK.size + length]
        assert zlib.crc32(body, zlib.crc32(bytes([kind]))) & 0xFFFFFFFF == crc, f"crc at {pos}"
        pos += CHUNK.size + length
        parts.append(body)
        if kind in (FULL, LAST):
            rec = pb.Record()
            rec.ParseFromString(b"".join(parts))
            out.append(rec)
            parts = []
    return out


def _key(item) -> str:
    return "/".join(item.nested_key) if item.nested_key else item.key


def history(path: Path) -> list[dict]:
    """The logged rows, each a dict of key -> value (JSON-decoded)."""
    return [
        {_key(it): json.loads(it.value_json) for it in r.history.item}
        for r in records(path)
        if r.WhichOneof("record_type") == "history"
    ]


def config(path: Path) -> dict:
    """The run's config as its run record and config records set it (later ones win)."""
    out: dict = {}
    for r in records(path):
        kind = r.WhichOneof("record_type")
        items = {"run": r.run.config.update, "config": r.config.update}.get(kind, [])
        for it in items:
            out[_key(it)] = json.loads(it.value_json)
    return out


def kinds(path: Path) -> list[str]:
    """The record types in order (run, config, history, artifact, ...)."""
    return [r.WhichOneof("record_type") for r in records(path)]
