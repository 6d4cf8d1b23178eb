"""msgpack encoding of the messages: ``encode(msg) -> bytes``, ``decode(bytes) -> msg``.

Wire format (schema 3): one msgpack map with sorted str keys: ``schema``, ``kind``, ``run``,
``sender`` and the fields of the kind (``protocol.messages``). An array is a map
``{"data": bin, "dtype": name, "shape": [int, ...]}`` with ``name`` in ``DTYPES`` and data in
little-endian C order; bool arrays are bit-packed (``np.packbits`` of the flat array, big bit
order, zero padding). A dict of arrays is a map name -> array map, a dict of floats a map
name -> float (finite). Floats are float64, ints msgpack ints. No ext types and no pickle,
ever. Encoding is deterministic, so the same message always gives the same bytes (the
golden files depend on it).

``decode`` raises only ``ProtocolError`` on bad input, whatever the bytes are.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import msgpack
import numpy as np

from protocol.errors import (
    BAD_ARRAY,
    BAD_DTYPE,
    BAD_SHAPE,
    BAD_TYPE,
    KIND,
    MISSING_FIELD,
    NON_FINITE,
    NOT_MSGPACK,
    RUN_ID,
    SCHEMA,
    TOO_LARGE,
    ProtocolError,
)
from protocol.messages import DTYPES, MESSAGE_TYPES, SCHEMA_VERSION, Message, canonical_array

__all__ = ["DEFAULT_MAX_BYTES", "ProtocolError", "decode", "encode"]

DEFAULT_MAX_BYTES = 64 * 1024 * 1024
MAX_NDIM = 8
MAX_DIM = 2**32  # per axis; products are checked against the byte count anyway
_COMMON = ("schema", "kind", "run", "sender")


# ---------------------------------------------------------------- encode


def _enc_array(a: Any, where: str) -> dict[str, Any]:
    arr = canonical_array(a)
    if arr.dtype.name not in DTYPES:
        raise ProtocolError(BAD_DTYPE, f"{where}: dtype {arr.dtype} not allowed on the wire")
    data = np.packbits(arr.reshape(-1)).tobytes() if arr.dtype == np.bool_ else arr.tobytes()
    return {"data": data, "dtype": arr.dtype.name, "shape": [int(d) for d in arr.shape]}


def _enc_value(wire: str, v: Any, where: str) -> Any:
    if wire == "int":
        if isinstance(v, bool) or not isinstance(v, int | np.integer):
            raise ProtocolError(BAD_TYPE, f"{where}: expected int, got {type(v).__name__}")
        if not -(2**63) <= int(v) < 2**64:  # msgpack's integer range
            raise ProtocolError(BAD_TYPE, f"{where}: {v} does not fit 64 bits")
        return int(v)
    if wire == "float":
        if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
            raise ProtocolError(BAD_TYPE, f"{where}: expected float, got {type(v).__name__}")
        return float(v)
    if wire == "bool":
        if not isinstance(v, bool | np.bool_):
            raise ProtocolError(BAD_TYPE, f"{where}: expected bool, got {type(v).__name__}")
        return bool(v)
    if wire == "str":
        if not isinstance(v, str):
            raise ProtocolError(BAD_TYPE, f"{where}: expected str, got {type(v).__name__}")
        return v
    if wire == "array":
        return _enc_array(v, where)
    if wire == "arrays":
        if not isinstance(v, Mapping) or not all(isinstance(k, str) for k in v):
            raise ProtocolError(BAD_TYPE, f"{where}: expected dict[str, array]")
        return {k: _enc_array(v[k], f"{where}[{k}]") for k in sorted(v)}
    if wire == "floats":
        if not isinstance(v, Mapping) or not all(isinstance(k, str) for k in v):
            raise ProtocolError(BAD_TYPE, f"{where}: expected dict[str, float]")
        return {k: _enc_value("float", v[k], f"{where}[{k}]") for k in sorted(v)}
    raise AssertionError(wire)


def encode(msg: Message) -> bytes:
    """The wire bytes of ``msg`` (deterministic). Raises ProtocolError for unencodable fields."""
    if type(msg) not in MESSAGE_TYPES.values():
        raise ProtocolError(KIND, f"not a protocol message: {type(msg).__name__}")
    out: dict[str, Any] = {"kind": msg.KIND}
    for f in dataclasses.fields(msg):
        out[f.name] = _enc_value(f.metadata["wire"], getattr(msg, f.name), f.name)
    return msgpack.packb({k: out[k] for k in sorted(out)}, use_bin_type=True)


# ---------------------------------------------------------------- decode


def _dec_array(v: Any, where: str) -> np.ndarray:
    if not isinstance(v, dict) or set(v) != {"data", "dtype", "shape"}:
        raise ProtocolError(BAD_ARRAY, f"{where}: expected a map of data, dtype, shape")
    data, dtype, shape = v["data"], v["dtype"], v["shape"]
    if not isinstance(data, bytes):
        raise ProtocolError(BAD_ARRAY, f"{where}: data is not bin")
    if not isinstance(dtype, str) or dtype not in DTYPES:
        raise ProtocolError(BAD_DTYPE, f"{where}: dtype {dtype!r} not allowed")
    if (
        not isinstance(shape, list)
        or len(shape) > MAX_NDIM
        or not all(type(d) is int and 0 <= d < MAX_DIM for d in shape)
    ):
        raise ProtocolError(BAD_SHAPE, f"{where}: bad shape {shape!r}")
    n = math.prod(shape)
    dt = np.dtype(dtype).newbyteorder("<")
    if dt == np.bool_:
        if len(data) != (n + 7) // 8:
            raise ProtocolError(BAD_ARRAY, f"{where}: {len(data)} bytes for {n} bits")
        bits = np.unpackbits(np.frombuffer(data, dtype=np.uint8))
        if bits[n:].any():  # canonical form only: one encoding per array
            raise ProtocolError(BAD_ARRAY, f"{where}: non-zero padding bits")
        return bits[:n].astype(np.bool_).reshape(tuple(shape))
    if len(data) != n * dt.itemsize:
        raise ProtocolError(BAD_ARRAY, f"{where}: {len(data)} bytes for {n} x {dtype}")
    # an owned, writable, native-order copy (torch.from_numpy wants writable arrays)
    return np.frombuffer(data, dtype=dt).astype(np.dtype(dtype), copy=True).reshape(tuple(shape))


_SCALARS = {"int": int, "float": float, "bool": bool, "str": str}


def _dec_value(wire: str, v: Any, where: str, choices: tuple[str, ...] | None) -> Any:
    scalar = _SCALARS.get(wire)
    if scalar is not None:
        if type(v) is not scalar:  # exact: a bool is no int here, an int no float
            raise ProtocolError(BAD_TYPE, f"{where}: expected {wire}")
        if wire == "float" and not math.isfinite(v):
            raise ProtocolError(NON_FINITE, f"{where}: {v}")
        if wire == "str" and choices is not None and v not in choices:
            raise ProtocolError(BAD_TYPE, f"{where}: {v!r} not one of {choices}")
        return v
    if wire == "array":
        return _dec_array(v, where)
    if wire == "arrays":
        if not isinstance(v, dict):
            raise ProtocolError(BAD_TYPE, f"{where}: expected a map of arrays")
        if not all(type(k) is str for k in v):
            raise ProtocolError(BAD_TYPE, f"{where}: names must be str")
        return {k: _dec_array(a, f"{where}[{k}]") for k, a in v.items()}
    if wire == "floats":
        if not isinstance(v, dict):
            raise ProtocolError(BAD_TYPE, f"{where}: expected a map of floats")
        if not all(type(k) is str for k in v):
            raise ProtocolError(BAD_TYPE, f"{where}: names must be str")
        return {k: _dec_value("float", x, f"{where}[{k}]", None) for k, x in v.items()}
    raise AssertionError(wire)


def _no_ext(code: int, data: bytes) -> Any:
    raise ValueError(f"ext type {code}")


def decode(
    data: bytes,
    *,
    max_bytes: int = DEFAULT_MAX_BYTES,
    run: str | None = None,
    expect: type[Message] | tuple[type[Message], ...] | None = None,
) -> Message:
    """The message in ``data``; raises ``ProtocolError`` (and nothing else) when it is bad.

    ``max_bytes`` caps the payload before anything is unpacked; ``run`` (optional) rejects
    other runs' messages with ``run_id``; ``expect`` (optional) restricts the kinds (``kind``).
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        raise ProtocolError(BAD_TYPE, f"payload is {type(data).__name__}, not bytes")
    size = data.nbytes if isinstance(data, memoryview) else len(data)
    if size > max_bytes:
        raise ProtocolError(TOO_LARGE, f"{size} bytes > {max_bytes}")
    try:
        # explicit caps: no length prefix can make msgpack allocate beyond the payload size
        obj = msgpack.unpackb(
            data,
            raw=False,
            use_list=True,
            strict_map_key=True,
            ext_hook=_no_ext,
            max_bin_len=max_bytes,
            max_str_len=min(max_bytes, 1 << 20),
            max_array_len=min(max_bytes, 1 << 16),
            max_map_len=min(max_bytes, 1 << 16),
            max_ext_len=0,
        )
    except Exception as e:  # msgpack raises several types (ExtraData, FormatError, ...)
        raise ProtocolError(NOT_MSGPACK, f"{type(e).__name__}: {e}") from None
    try:
        return _decode_obj(obj, run, expect)
    except ProtocolError:
        raise
    except Exception as e:  # defence in depth: a decoder bug must not crash the receiver
        raise ProtocolError(BAD_TYPE, f"unexpected {type(e).__name__}: {e}") from None


def _decode_obj(obj: Any, run: str | None, expect: Any) -> Message:
    if not isinstance(obj, dict):
        raise ProtocolError(BAD_TYPE, f"top level is {type(obj).__name__}, not a map")
    if "schema" not in obj:
        raise ProtocolError(MISSING_FIELD, "schema")
    if type(obj["schema"]) is not int or obj["schema"] != SCHEMA_VERSION:
        raise ProtocolError(SCHEMA, f"schema {obj['schema']!r}, this side speaks {SCHEMA_VERSION}")
    if "kind" not in obj:
        raise ProtocolError(MISSING_FIELD, "kind")
    kind = obj["kind"]
    cls = MESSAGE_TYPES.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ProtocolError(KIND, f"unknown kind {kind!r}")
    if expect is not None and not issubclass(cls, expect):
        raise ProtocolError(KIND, f"unexpected kind {kind!r}")
    fields = dataclasses.fields(cls)
    extra = set(obj) - {f.name for f in fields} - {"kind"}
    if extra:
        raise ProtocolError(
            SCHEMA, f"fields not in schema {SCHEMA_VERSION}: {sorted(map(repr, extra))}"
        )
    # cheap header checks first: a wrong run is rejected before any array is copied
    for name in ("run", "sender"):
        if name not in obj:
            raise ProtocolError(MISSING_FIELD, name)
        if type(obj[name]) is not str:
            raise ProtocolError(BAD_TYPE, f"{name}: expected str")
    if run is not None and obj["run"] != run:
        raise ProtocolError(RUN_ID, f"run {obj['run']!r}, expected {run!r}")
    values = {}
    for f in fields:
        if f.name not in obj:
            raise ProtocolError(MISSING_FIELD, f.name)
        values[f.name] = _dec_value(f.metadata["wire"], obj[f.name], f.name, f.metadata["choices"])
    return cls(**values)
