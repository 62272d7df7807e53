"""Bus records as JSON: the JSON Schema of a channel's dtype, and records to and from JSON objects.

MCAP files of ballu-rt use the ``json`` message encoding with ``jsonschema`` schemas, which Foxglove and the
``mcap`` Python reader open without any ballu-rt code. A field of shape ``(3,)`` becomes an array of 3
numbers; a non-finite float (NaN, ±inf, not valid JSON) is written as ``null`` and read back as NaN.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from ballu_rt.errors import BalluError


def _scalar_schema(kind: str) -> dict[str, Any]:
    if kind == "b":
        return {"type": "boolean"}
    if kind in "iu":
        return {"type": "integer"}
    if kind == "f":
        return {"type": ["number", "null"]}
    raise BalluError(f"dtype kind {kind!r} cannot be logged as JSON")


def json_schema(channel: str, dtype: np.dtype) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a record of a structured ``dtype``."""
    if dtype.names is None:
        raise BalluError(f"channel {channel!r}: expected a structured dtype, got {dtype}")
    props: dict[str, Any] = {}
    for name in dtype.names:
        sub = dtype.fields[name][0]
        base, shape = (sub.subdtype if sub.subdtype is not None else (sub, ()))
        schema = _scalar_schema(base.kind)
        for n in reversed(shape):
            schema = {"type": "array", "items": schema, "minItems": n, "maxItems": n}
        props[name] = schema
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": channel, "type": "object",
            "properties": props, "required": list(dtype.names), "additionalProperties": False}


def _clean(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value


class RecordEncoder:
    """Turns records of one dtype into JSON bytes, quickly (one ``tolist`` per field and batch)."""

    def __init__(self, dtype: np.dtype) -> None:
        self.dtype = dtype
        self.names = dtype.names
        self._float_fields = [i for i, n in enumerate(dtype.names)
                              if (dtype.fields[n][0].subdtype or (dtype.fields[n][0],))[0].kind == "f"]

    def encode_many(self, records: np.ndarray) -> list[bytes]:
        columns = []
        for i, name in enumerate(self.names):
            column = records[name]
            values = column.tolist()
            if i in self._float_fields and not np.isfinite(column).all():
                values = [_clean(v) for v in values]
            columns.append(values)
        dumps = json.JSONEncoder(separators=(",", ":")).encode
        return [dumps(dict(zip(self.names, row, strict=True))).encode() for row in zip(*columns, strict=True)]


def decode_records(messages: list[bytes], dtype: np.dtype) -> np.ndarray:
    """JSON messages back to a structured array of ``dtype`` (null → NaN)."""
    out = np.zeros(len(messages), dtype=dtype)
    names = dtype.names
    for i, data in enumerate(messages):
        obj = json.loads(data)
        out[i] = tuple(_nan(obj[n]) for n in names)
    return out


def _nan(value: Any) -> Any:
    if value is None:
        return math.nan
    if isinstance(value, list):
        return [_nan(v) for v in value]
    return value


def dtype_to_json(dtype: np.dtype) -> str:
    """The exact numpy dtype, kept in the MCAP channel's metadata so that float32 comes back as float32."""
    return json.dumps([[n, dtype.fields[n][0].base.str, list(dtype.fields[n][0].shape)] for n in dtype.names])


def dtype_from_json(text: str) -> np.dtype:
    return np.dtype([(n, s, tuple(shape)) if shape else (n, s) for n, s, shape in json.loads(text)])


def dtype_from_schema(schema: dict[str, Any]) -> np.dtype:
    """The structured dtype of a schema made by ``json_schema`` (int64 / float64 / bool, shapes kept)."""
    fields = []
    for name, prop in schema["properties"].items():
        shape = []
        while prop.get("type") == "array":
            shape.append(int(prop["maxItems"]))
            prop = prop["items"]
        kind = prop["type"]
        kinds = {"integer": np.int64, "boolean": np.bool_}
        base = kinds.get(kind if isinstance(kind, str) else "", np.float64)
        fields.append((name, base, tuple(shape)) if shape else (name, base))
    return np.dtype(fields)
