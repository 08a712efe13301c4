"""msgpack codec for bus payloads.

Numpy arrays are written as flat lists of floats (row-major), numpy scalars as
plain numbers, and ``bytes`` as msgpack bin. Decoding gives plain Python
containers; ``shared.messages`` turns the fields of a known key back into arrays
of the right shape.
"""

from __future__ import annotations

import msgpack
import numpy as np

from shared.exceptions import DecodeError


def _default(obj):
    if isinstance(obj, np.ndarray):
        if obj.dtype == np.uint8 and obj.ndim >= 2:
            return obj.tobytes()  # images travel as raw bytes
        return obj.astype(float).ravel().tolist()
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, (tuple, set, frozenset)):
        return list(obj)
    raise TypeError(f"cannot encode {type(obj).__name__}")


def encode(message: dict) -> bytes:
    """Pack a message map into msgpack bytes."""
    return msgpack.packb(message, default=_default, use_bin_type=True)


def decode(payload: bytes) -> dict:
    """Unpack msgpack bytes into a map; raise DecodeError for anything else."""
    try:
        obj = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise DecodeError(f"undecodable payload ({type(exc).__name__})") from exc
    if not isinstance(obj, dict):
        raise DecodeError(f"payload is a {type(obj).__name__}, expected a map")
    return obj
