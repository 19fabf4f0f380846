"""The bus codec: msgpack with numpy arrays as raw little-endian bytes plus dtype and shape (DESIGN §4).

Decoded arrays are read-only: a message read from the bus is shared, not owned (copy an array to change it).
"""

from __future__ import annotations

import struct
from typing import Any

import msgpack
import numpy as np

_EXT_ARRAY = 1
_EXT_SCALAR = 2


class CodecError(ValueError):
    """Bytes that are not a message this codec wrote, or a value it cannot carry."""


# Array headers by (dtype, shape) and back by header bytes: messages repeat a few of each (bounded caches).
_HEADS: dict[tuple, tuple[bytes, np.dtype]] = {}
_SHAPES: dict[bytes, tuple[np.dtype, tuple[int, ...], int]] = {}
_CACHE_MAX = 1024


def _pack_array(a: np.ndarray) -> bytes:
    key = (a.dtype, a.shape)
    hit = _HEADS.get(key)
    if hit is None:
        if a.dtype.kind not in "biufc":
            raise CodecError(f"cannot encode arrays of dtype {a.dtype} (only bool and numeric dtypes)")
        le = a.dtype.newbyteorder("<") if a.dtype.byteorder not in ("|", "<", "=") else a.dtype
        if le.byteorder == "=" and not np.little_endian:  # pragma: no cover - big-endian hosts
            le = a.dtype.newbyteorder("<")
        # payload: dtype string length, dtype string, ndim, shape as int64s, then the raw bytes
        ds = le.str.encode()
        hit = (struct.pack(f"<B{len(ds)}sB{a.ndim}q", len(ds), ds, a.ndim, *a.shape), le)
        if len(_HEADS) >= _CACHE_MAX:
            _HEADS.clear()
        _HEADS[key] = hit
    head, le = hit
    if le is a.dtype and a.flags.c_contiguous:
        return head + a.tobytes()
    return head + np.ascontiguousarray(a, dtype=le).tobytes()


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return msgpack.ExtType(_EXT_ARRAY, _pack_array(obj))
    if isinstance(obj, np.generic):
        return msgpack.ExtType(_EXT_SCALAR, _pack_array(np.asarray(obj)))
    if hasattr(obj, "model_dump"):
        return obj.model_dump()
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise CodecError(f"cannot encode a value of type {type(obj).__name__}")


def _unpack_array(data: bytes) -> np.ndarray:
    try:
        n_ds = data[0]
        off = 2 + n_ds + 8 * data[1 + n_ds]
    except (IndexError, TypeError) as e:
        raise CodecError(f"bad array header: {e}") from e
    head = data[:off]
    hit = _SHAPES.get(head)
    if hit is None:
        try:
            dtype = np.dtype(data[1:1 + n_ds].decode())
            ndim = data[1 + n_ds]
            shape = struct.unpack_from(f"<{ndim}q", data, 2 + n_ds)
        except (IndexError, struct.error, TypeError, UnicodeDecodeError) as e:
            raise CodecError(f"bad array header: {e}") from e
        n = 1
        for d in shape:
            n *= d
        if dtype.kind not in "biufc" or any(d < 0 for d in shape):
            raise CodecError(f"array payload of {len(data) - off} bytes does not match {dtype} {shape}")
        hit = (dtype, shape, n)
        if len(_SHAPES) >= _CACHE_MAX:
            _SHAPES.clear()
        _SHAPES[head] = hit
    dtype, shape, n = hit
    if len(data) - off != n * dtype.itemsize:
        raise CodecError(f"array payload of {len(data) - off} bytes does not match {dtype} {shape}")
    # an owned, aligned copy, read-only: one decoded message may be handed to every reader of its entry
    # (InMemoryBus), so no reader may write into it (copy it to change it)
    a = np.frombuffer(data, dtype=dtype, offset=off, count=n).reshape(shape).copy()
    a.flags.writeable = False
    return a


def _ext_hook(code: int, data: bytes) -> Any:
    if code == _EXT_ARRAY:
        return _unpack_array(data)
    if code == _EXT_SCALAR:
        return _unpack_array(data)[()]
    raise CodecError(f"unknown msgpack extension type {code}")


def encode(obj: Any) -> bytes:
    """Serialise a message (pydantic model, dict, list, scalars, numpy arrays) to bytes."""
    try:
        return msgpack.packb(obj, default=_default, use_bin_type=True, strict_types=False)
    except CodecError:
        raise
    except (TypeError, ValueError, OverflowError) as e:
        raise CodecError(str(e)) from e


def decode(data: bytes) -> Any:
    """The inverse of encode; raises CodecError on bytes it cannot read."""
    try:
        return msgpack.unpackb(data, ext_hook=_ext_hook, raw=False, strict_map_key=False)
    except CodecError:
        raise
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError, TypeError) as e:
        raise CodecError(f"undecodable message: {e}") from e
