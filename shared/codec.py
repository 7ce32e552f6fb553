"""msgpack codec for every rtmba message.

numpy arrays travel as msgpack extension type 1 whose body is itself msgpack:
``[dtype_str, shape_list, raw_bytes]`` in C order, little-endian dtypes only.
Decoding enforces size caps so a hostile or broken peer cannot make a service
allocate without bound.
"""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np

NDARRAY_EXT = 1
MAX_MESSAGE_BYTES = 64 * 1024 * 1024
MAX_ARRAY_ELEMENTS = 8 * 1024 * 1024
ALLOWED_DTYPES = frozenset({"<f8", "<f4", "<i8", "<i4", "<i2", "|i1", "|u1", "|b1", "<u4", "<u8"})


class DecodeError(ValueError):
    """A payload that is not a well-formed rtmba message body."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        arr = np.ascontiguousarray(obj)
        dtype = arr.dtype.newbyteorder("<") if arr.dtype.byteorder == ">" else arr.dtype
        arr = arr.astype(dtype, copy=False)
        body = msgpack.packb([arr.dtype.str, list(arr.shape), arr.tobytes()], use_bin_type=True)
        return msgpack.ExtType(NDARRAY_EXT, body)
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _ext_hook(code: int, data: bytes) -> Any:
    if code != NDARRAY_EXT:
        raise DecodeError("bad_extension", f"unknown msgpack extension type {code}")
    try:
        dtype_str, shape, raw = msgpack.unpackb(data, raw=False, use_list=True)
    except Exception as exc:  # noqa: BLE001 - any failure here is a malformed array
        raise DecodeError("bad_array", f"array header does not decode ({exc})") from exc
    if not isinstance(dtype_str, str) or dtype_str not in ALLOWED_DTYPES:
        raise DecodeError("bad_array", f"dtype {dtype_str!r} is not allowed")
    if not isinstance(shape, list) or not all(isinstance(n, int) and n >= 0 for n in shape):
        raise DecodeError("bad_array", f"shape {shape!r} is not a list of sizes")
    if len(shape) > 8:
        raise DecodeError("bad_array", f"{len(shape)} dimensions is more than 8")
    count = int(np.prod(shape, dtype=np.int64)) if shape else 1
    if count > MAX_ARRAY_ELEMENTS:
        raise DecodeError("too_large", f"array of {count} elements exceeds {MAX_ARRAY_ELEMENTS}")
    dtype = np.dtype(dtype_str)
    if not isinstance(raw, bytes) or len(raw) != count * dtype.itemsize:
        raise DecodeError("bad_array", "array body length does not match dtype and shape")
    return np.frombuffer(raw, dtype=dtype).reshape(shape).copy()


def encode(obj: Any) -> bytes:
    """Encode plain data (dicts, lists, scalars, numpy arrays) to bytes."""
    return msgpack.packb(obj, default=_default, use_bin_type=True)


def decode(payload: bytes) -> Any:
    """Decode bytes produced by :func:`encode`; raises :class:`DecodeError` on anything else."""
    if len(payload) > MAX_MESSAGE_BYTES:
        raise DecodeError("too_large", f"{len(payload)} bytes exceeds {MAX_MESSAGE_BYTES}")
    try:
        return msgpack.unpackb(
            payload,
            raw=False,
            ext_hook=_ext_hook,
            strict_map_key=True,
            max_bin_len=MAX_MESSAGE_BYTES,
            max_str_len=1024 * 1024,
            max_array_len=MAX_ARRAY_ELEMENTS,
            max_map_len=1024 * 1024,
        )
    except DecodeError:
        raise
    except Exception as exc:  # noqa: BLE001 - msgpack raises many types for garbage
        raise DecodeError("malformed", f"not msgpack ({type(exc).__name__}: {exc})") from exc
