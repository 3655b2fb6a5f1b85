"""A data-only encoding of runtime state (the pythonfmu FMU's fmi2GetFMUstate), never pickle.

The state an importer hands back to ``fmi2SetFMUstate`` is bytes it could have crafted.  This codec
turns a tree of numbers, strings, lists, tuples, dicts, NumPy arrays and noisesel's own dataclasses into
JSON and back.  Decoding builds only those types: a dataclass is named by module and qualified name and
must be a dataclass defined in a ``noisesel`` module; an array must be of a numeric dtype and its bytes
must match its shape.  Anything else is a :class:`ValueError`.  A version tag and a SHA-256 digest of the
payload catch a buffer from another build or a damaged one.
"""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import importlib
import json
from typing import Any

import numpy as np

__all__ = ["encode", "decode"]

VERSION = 1
#: numeric dtypes an array may have (no object arrays)
_DTYPES = {"float64", "float32", "int64", "int32", "int8", "uint8", "bool"}
MAX_DEPTH = 64


def _enc(x: Any, depth: int = 0):
    if depth > MAX_DEPTH:
        raise ValueError("state nested too deeply")
    if x is None or isinstance(x, (bool, int, float, str)):
        return x if not isinstance(x, float) or np.isfinite(x) else {"__f__": repr(x)}
    if isinstance(x, np.generic):
        return _enc(x.item(), depth)
    if isinstance(x, np.ndarray):
        a = np.ascontiguousarray(x)
        if a.dtype.name not in _DTYPES:
            raise ValueError(f"cannot encode an array of dtype {a.dtype}")
        return {"__nd__": a.dtype.name, "shape": list(a.shape), "data": base64.b64encode(a.tobytes()).decode()}
    if isinstance(x, tuple):
        return {"__tuple__": [_enc(v, depth + 1) for v in x]}
    if isinstance(x, list):
        return [_enc(v, depth + 1) for v in x]
    if isinstance(x, dict):
        if not all(isinstance(k, str) for k in x):
            return {"__items__": [[_enc(k, depth + 1), _enc(v, depth + 1)] for k, v in x.items()]}
        return {"__dict__": {k: _enc(v, depth + 1) for k, v in x.items()}}
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        cls = type(x)
        return {"__dc__": f"{cls.__module__}:{cls.__qualname__}",
                "fields": {f.name: _enc(getattr(x, f.name), depth + 1) for f in dataclasses.fields(x)}}
    raise ValueError(f"cannot encode a {type(x).__name__}")


def _dataclass(name: str) -> type:
    module, _, qual = name.partition(":")
    if not (module == "noisesel" or module.startswith("noisesel.")) or not qual or "<" in qual:
        raise ValueError(f"{name!r} is not one of noisesel's state types")
    obj: Any = importlib.import_module(module)
    for part in qual.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            raise ValueError(f"{name!r} is not one of noisesel's state types")
    if not (isinstance(obj, type) and dataclasses.is_dataclass(obj)):
        raise ValueError(f"{name!r} is not a dataclass")
    return obj


def _dec(x: Any, depth: int = 0):
    if depth > MAX_DEPTH:
        raise ValueError("state nested too deeply")
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    if isinstance(x, list):
        return [_dec(v, depth + 1) for v in x]
    if not isinstance(x, dict) or len(x) not in (1, 2, 3):
        raise ValueError("not a state node")
    if "__f__" in x:
        v = float(x["__f__"])
        if np.isfinite(v):
            raise ValueError("a finite number in a non-finite slot")
        return v
    if "__nd__" in x:
        dtype, shape = x["__nd__"], x.get("shape")
        if dtype not in _DTYPES or not isinstance(shape, list) or not all(isinstance(s, int) and s >= 0
                                                                           for s in shape):
            raise ValueError("a malformed array")
        raw = base64.b64decode(x.get("data", ""), validate=True)
        count = int(np.prod(shape, dtype=np.int64)) if shape else 1
        if len(raw) != count * np.dtype(dtype).itemsize:
            raise ValueError("an array whose bytes do not match its shape")
        return np.frombuffer(raw, dtype=dtype).reshape(shape).copy()
    if "__tuple__" in x:
        return tuple(_dec(v, depth + 1) for v in x["__tuple__"])
    if "__dict__" in x:
        return {str(k): _dec(v, depth + 1) for k, v in x["__dict__"].items()}
    if "__items__" in x:
        return {_dec(k, depth + 1): _dec(v, depth + 1) for k, v in x["__items__"]}
    if "__dc__" in x:
        cls = _dataclass(str(x["__dc__"]))
        fields = x.get("fields")
        names = {f.name for f in dataclasses.fields(cls)}
        if not isinstance(fields, dict) or set(fields) != names:
            raise ValueError(f"the fields of {x['__dc__']} do not match")
        obj = cls.__new__(cls)   # the fields as saved: no __init__ or __post_init__ runs
        for k, v in fields.items():
            object.__setattr__(obj, k, _dec(v, depth + 1))
        return obj
    raise ValueError("not a state node")


def encode(x: Any) -> str:
    """``x`` as text: a JSON document with a version and a digest of its payload."""
    payload = json.dumps(_enc(x), separators=(",", ":"), allow_nan=False)
    digest = hashlib.sha256(payload.encode()).hexdigest()
    return json.dumps({"noisesel_state": VERSION, "sha256": digest, "payload": payload})


def decode(text: str) -> Any:
    """The value :func:`encode` wrote; a :class:`ValueError` for anything else."""
    try:
        outer = json.loads(text)
        if not isinstance(outer, dict) or outer.get("noisesel_state") != VERSION:
            raise ValueError("not a noisesel state of this version")
        payload = outer["payload"]
        if not isinstance(payload, str) or hashlib.sha256(payload.encode()).hexdigest() != outer.get("sha256"):
            raise ValueError("the state's digest does not match its contents")
        return _dec(json.loads(payload))
    except (KeyError, TypeError, json.JSONDecodeError, RecursionError, base64.binascii.Error) as exc:
        raise ValueError(f"a malformed state ({exc})") from None
