"""The measurement message ``stereodist.measurement/1``: JSON Schema, validator, encoder.

One JSON object per measured frame pair, the same on every output (JSON lines, UDP,
WebSocket, MCAP). ``docs/stream-schema.md`` is the human description and versioning
policy; :data:`MEASUREMENT_SCHEMA` is the machine-checkable one (JSON Schema 2020-12,
usable with any JSON Schema library), and :func:`validate` checks a message against it
with no extra dependency (a small interpreter of the keywords the schema uses, so the
dict and the check cannot drift apart).

SYNOPSIS
    >>> msg = example_measurement()
    >>> validate(msg)            # returns None when the message is valid
    >>> bad = dict(msg, state="OK")
    >>> validate(bad)
    Traceback (most recent call last):
    ...
    stereodist.outputs.schema.SchemaError: stereodist.measurement/1: state: 'OK' is not one of \
['VALID', 'DEGRADED', 'INVALID']
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

import numpy as np

from stereodist.errors import InputError
from stereodist.live.measurement import SCHEMA_NAME
from stereodist.state import STATES

FRAME_PAIR_SCHEMA_NAME = "stereodist.frame_pair/1"

#: The fields every measurement message carries (``MEASUREMENT_SCHEMA["required"]``).
MEASUREMENT_REQUIRED = (
    "schema",
    "frame",
    "t_capture_s",
    "latency_ms",
    "distance_mm",
    "sigma_mm",
    "state",
    "reasons",
    "targets",
    "skew_ms",
    "fps",
)

_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_NONNEG_OR_NULL = {"type": ["number", "null"], "minimum": 0}

MEASUREMENT_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "stereodist.measurement/1",
    "title": SCHEMA_NAME,
    "description": "One stereodist measurement (one processed frame pair). Units: mm, px, s, ms. "
    "3D points are in the left camera frame L (docs/conventions.md). Consumers must ignore "
    "fields they do not know; a change of meaning or type bumps the version.",
    "type": "object",
    "required": list(MEASUREMENT_REQUIRED),
    "properties": {
        "schema": {"const": SCHEMA_NAME},
        "frame": {
            "type": "integer",
            "minimum": -1,
            "description": "pair index from 0; a watchdog alarm carries the last index seen, "
            "or -1 before any pair",
        },
        "t_capture_s": {
            **_NUM_OR_NULL,
            "description": "capture time of the pair (source clock), s; null in a watchdog "
            "alarm before any pair",
        },
        "latency_ms": {**_NONNEG_OR_NULL, "description": "capture (or arrival) to publish, ms"},
        "distance_mm": {
            **_NONNEG_OR_NULL,
            "description": "distance between the two named targets; null unless measured",
        },
        "sigma_mm": {**_NONNEG_OR_NULL, "description": "1-sigma of distance_mm"},
        "state": {"enum": list(STATES)},
        "reasons": {
            "type": "array",
            "items": {"type": "string", "minLength": 1},
            "description": "why the state is not VALID (may be empty when VALID)",
        },
        "targets": {"type": "array", "items": {"$ref": "#/$defs/target"}},
        "skew_ms": {**_NUM_OR_NULL, "description": "t_right - t_left of the pair, ms"},
        "fps": {**_NONNEG_OR_NULL, "description": "measured processing rate, pairs/s"},
        "closing_speed_mm_s": {
            **_NUM_OR_NULL,
            "description": "-d(distance)/dt from the temporal filter, mm/s (positive: the "
            "targets approach each other); null when unknown (filter just restarted or off) "
            "or INVALID",
        },
        "closing_speed_sigma_mm_s": {
            **_NONNEG_OR_NULL,
            "description": "1-sigma of closing_speed_mm_s; null with it",
        },
        "time_to_contact_s": {
            **_NONNEG_OR_NULL,
            "description": "distance_mm / closing_speed_mm_s at constant speed, s; null unless "
            "the closing speed is positive by at least 2 sigma",
        },
        "time_to_contact_sigma_s": {
            **_NONNEG_OR_NULL,
            "description": "1-sigma of time_to_contact_s; null with it",
        },
        "motion": {
            "enum": ["approaching", "leaving", "still", None],
            "description": "the closing speed in words: approaching (>= 2 sigma), leaving "
            "(<= -2 sigma), still (in between); null when unknown",
        },
        "time_to_contact_reason": {
            "type": ["string", "null"],
            "description": "null when time_to_contact_s is a number; else why not, with a "
            "stable prefix: 'leaving:', 'still:', 'unknown:' (no speed yet), 'invalid:'",
        },
        "mouth_open_mm": {
            **_NONNEG_OR_NULL,
            "description": "the mouth's inner-lip gap, mm (only when a face-mouth target "
            "or fixed:...,check=face runs); null when the lips are not seen",
        },
        "mouth_open_sigma_mm": {
            **_NONNEG_OR_NULL,
            "description": "1-sigma of mouth_open_mm; null with it",
        },
        "mouth_state": {
            "enum": ["open", "closed", None],
            "description": "open / closed with hysteresis; null when unknown",
        },
    },
    "additionalProperties": True,
    "allOf": [
        {
            "if": {"properties": {"state": {"const": "VALID"}}},
            "then": {"properties": {"distance_mm": {"type": "number"}}},
        },
        {
            "if": {"properties": {"state": {"const": "INVALID"}}},
            "then": {"properties": {"distance_mm": {"type": "null"}, "sigma_mm": {"type": "null"}}},
        },
        {
            "if": {"properties": {"state": {"enum": ["DEGRADED", "INVALID"]}}},
            "then": {"properties": {"reasons": {"minItems": 1}}},
        },
        {
            "if": {
                "properties": {"mouth_open_mm": {"type": "null"}},
                "required": ["mouth_open_mm"],
            },
            "then": {"properties": {"mouth_open_sigma_mm": {"type": "null"}}},
        },
    ],
    "$defs": {
        "target": {
            "type": "object",
            "required": ["name", "xyz_mm"],
            "properties": {
                "name": {"type": "string", "minLength": 1},
                "xyz_mm": {"$ref": "#/$defs/vec3_or_null"},
                "left_px": {"$ref": "#/$defs/vec2_or_null"},
                "right_px": {"$ref": "#/$defs/vec2_or_null"},
                "disparity_px": _NUM_OR_NULL,
                "kind": {
                    "type": "string",
                    "minLength": 1,
                    "description": "the registered target kind (red-circles, marker, point, "
                    "cup-rim, fixed, face-mouth, ...)",
                },
                "primitive": {
                    "oneOf": [
                        {"type": "null"},
                        {"$ref": "#/$defs/point_primitive"},
                        {"$ref": "#/$defs/circle_primitive"},
                    ],
                    "description": "what the distance was measured on (frame L); null "
                    "when not measured",
                },
                "note": {"type": "string", "description": "why the target was not found"},
                "extra": {
                    "$ref": "#/$defs/extra",
                    "description": "kind-specific details (numbers, strings, booleans, "
                    "flat lists of at most 8 numbers or strings, and objects of these): e.g. "
                    "a marker's fitted side, a rim's visible arc, a taught point's face check",
                },
            },
            "additionalProperties": True,
        },
        "point_primitive": {
            "type": "object",
            "required": ["type", "xyz_mm", "sigma_mm"],
            "properties": {
                "type": {"const": "point"},
                "xyz_mm": {"$ref": "#/$defs/vec3"},
                "sigma_mm": {"$ref": "#/$defs/vec3_or_null"},
            },
            "additionalProperties": True,
        },
        "circle_primitive": {
            "type": "object",
            "required": ["type", "centre_mm", "normal", "radius_mm"],
            "properties": {
                "type": {"const": "circle"},
                "centre_mm": {"$ref": "#/$defs/vec3"},
                "normal": {"$ref": "#/$defs/vec3"},
                "radius_mm": {"type": "number", "minimum": 0},
                "centre_sigma_mm": {"$ref": "#/$defs/vec3_or_null"},
                "normal_sigma": {"$ref": "#/$defs/vec3_or_null"},
                "radius_sigma_mm": _NONNEG_OR_NULL,
            },
            "additionalProperties": True,
        },
        "extra": {
            "type": "object",
            "additionalProperties": {"$ref": "#/$defs/extra_value"},
        },
        "extra_value": {
            "oneOf": [
                {"type": ["string", "number", "boolean"]},
                {"type": "array", "items": {"type": ["number", "string"]}, "maxItems": 8},
                {"$ref": "#/$defs/extra"},
            ]
        },
        "vec3": {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3},
        "vec3_or_null": {
            "type": ["array", "null"],
            "items": _NUM,
            "minItems": 3,
            "maxItems": 3,
        },
        "vec2_or_null": {
            "type": ["array", "null"],
            "items": _NUM,
            "minItems": 2,
            "maxItems": 2,
        },
    },
}

#: Per-pair record of an MCAP recording (channel ``/stereodist/pair``).
FRAME_PAIR_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": FRAME_PAIR_SCHEMA_NAME,
    "type": "object",
    "required": ["schema", "index", "t_left_s", "t_right_s", "format"],
    "properties": {
        "schema": {"const": FRAME_PAIR_SCHEMA_NAME},
        "index": {"type": "integer", "minimum": 0},
        "t_left_s": _NUM,
        "t_right_s": _NUM,
        "format": {"enum": ["jpeg", "png"]},
        "source_left_hash": {"type": "string"},
        "source_right_hash": {"type": "string"},
        "truth": {"type": ["object", "null"]},
        "meta": {"type": "object"},
    },
}


class SchemaError(InputError):
    """A message does not conform to its schema; the text names the field and the problem."""


# --- a small JSON Schema interpreter (the keywords used above) -----------------------------

_TYPES = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list | tuple),
    "string": lambda v: isinstance(v, str),
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v),
    "boolean": lambda v: isinstance(v, bool),
    "null": lambda v: v is None,
}


def _resolve(ref: str, root: dict[str, Any]) -> dict[str, Any]:
    if not ref.startswith("#/"):
        raise ValueError(f"only local $ref supported, got {ref!r}")
    node: Any = root
    for part in ref[2:].split("/"):
        node = node[part]
    return node


def _check(value: Any, schema: dict[str, Any], root: dict[str, Any], path: str) -> list[str]:
    where = path or "message"
    if "$ref" in schema:
        return _check(value, _resolve(schema["$ref"], root), root, path)
    errs: list[str] = []
    if "type" in schema:
        types = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
        if not any(_TYPES[t](value) for t in types):
            got = type(value).__name__
            if isinstance(value, float) and not math.isfinite(value):
                got = f"non-finite number {value}"
            return [f"{where}: expected {' or '.join(types)}, got {got}"]
    if "const" in schema and value != schema["const"]:
        errs.append(f"{where}: must be {schema['const']!r}, got {value!r}")
    if "enum" in schema and value not in schema["enum"]:
        errs.append(f"{where}: {value!r} is not one of {schema['enum']}")
    if _TYPES["number"](value):
        if "minimum" in schema and value < schema["minimum"]:
            errs.append(f"{where}: {value} is below the minimum {schema['minimum']}")
        if "maximum" in schema and value > schema["maximum"]:
            errs.append(f"{where}: {value} is above the maximum {schema['maximum']}")
    if isinstance(value, str):
        if "minLength" in schema and len(value) < schema["minLength"]:
            errs.append(f"{where}: string shorter than {schema['minLength']}")
        if "pattern" in schema and not re.search(schema["pattern"], value):
            errs.append(f"{where}: {value!r} does not match {schema['pattern']!r}")
    if isinstance(value, list | tuple):
        if "minItems" in schema and len(value) < schema["minItems"]:
            errs.append(f"{where}: expected at least {schema['minItems']} items, got {len(value)}")
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            errs.append(f"{where}: expected at most {schema['maxItems']} items, got {len(value)}")
        if "items" in schema:
            for i, item in enumerate(value):
                errs += _check(item, schema["items"], root, f"{path}[{i}]")
    if isinstance(value, dict):
        for key in schema.get("required", []):
            if key not in value:
                errs.append(f"{where}: missing required field {key!r}")
        props = schema.get("properties", {})
        for key, sub in props.items():
            if key in value:
                errs += _check(value[key], sub, root, f"{path}.{key}" if path else key)
        more = schema.get("additionalProperties", True)
        if more is False:
            extra = sorted(set(value) - set(props))
            if extra:
                errs.append(f"{where}: unexpected field(s) {extra}")
        elif isinstance(more, dict):
            for key in sorted(set(value) - set(props)):
                errs += _check(value[key], more, root, f"{path}.{key}" if path else key)
    for sub in schema.get("allOf", []):
        errs += _check(value, sub, root, path)
    if "oneOf" in schema:
        results = [_check(value, sub, root, path) for sub in schema["oneOf"]]
        ok = sum(not r for r in results)
        if ok != 1:
            detail = min(results, key=len) if ok == 0 else []
            errs.append(
                f"{where}: matches {ok} of the {len(results)} alternatives"
                + (f" ({'; '.join(detail[:2])})" if detail else "")
            )
    if "if" in schema:
        branch = "then" if not _check(value, schema["if"], root, path) else "else"
        if branch in schema:
            errs += _check(value, schema[branch], root, path)
    return errs


def schema_errors(msg: Any, schema: dict[str, Any] = MEASUREMENT_SCHEMA) -> list[str]:
    """Every problem of ``msg`` against ``schema`` (empty list: valid)."""
    return _check(msg, schema, schema, "")


def validate(msg: Any, schema: dict[str, Any] = MEASUREMENT_SCHEMA) -> None:
    """Raise :class:`SchemaError` naming the first problems when ``msg`` is not valid.

    ARGUMENTS
        msg: (dict)
            A decoded message (e.g. ``json.loads`` of a JSON line or datagram).
        schema: (dict)
            Default :data:`MEASUREMENT_SCHEMA`.
    """
    errs = schema_errors(msg, schema)
    if errs:
        more = f" (and {len(errs) - 3} more)" if len(errs) > 3 else ""
        raise SchemaError(f"{schema.get('title', 'message')}: {'; '.join(errs[:3])}{more}")


# --- encoding -------------------------------------------------------------------------------


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


# one encoder for every message (``json.dumps`` with options builds a new one per call)
_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=False, default=_default)


def to_json(msg: dict[str, Any]) -> str:
    """Compact JSON text of a message (numpy scalars/arrays converted).

    RAISES
        InputError
            A value is NaN or infinite (JSON cannot carry it; a message would be silently
            wrong), or not serialisable.
    """
    try:
        return _ENCODER.encode(msg)
    except ValueError as exc:
        raise InputError(
            f"message frame {msg.get('frame')!r}: cannot encode as JSON ({exc}); "
            "use null for values that could not be measured"
        ) from exc
    except TypeError as exc:
        raise InputError(f"message frame {msg.get('frame')!r}: {exc}") from exc


def example_measurement() -> dict[str, Any]:
    """A valid example message (the one in ``docs/stream-schema.md``).

    A real message: frame 20 of ``stereodist.live.runner.run_live`` with
    ``--targets red-circles`` on the videos of ``sim.animated.write_videos(dir, 60)``
    (true distance 124.5108 mm; extra fields ``dy_px``, ``distance_raw_mm``, ``drops``
    are the live pipeline's diagnostics).
    """
    return {
        "schema": SCHEMA_NAME,
        "frame": 20,
        "t_capture_s": 0.666667,
        "latency_ms": 5.048,
        "distance_mm": 124.4756,
        "sigma_mm": 0.0327,
        "state": "VALID",
        "reasons": [],
        "targets": [
            {
                "name": "red-circle-1",
                "xyz_mm": [-61.9296, -16.7566, 188.685],
                "left_px": [211.119, 208.4191],
                "right_px": [115.8777, 214.0367],
                "disparity_px": 92.1012,
                "dy_px": 0.0082,
                "kind": "red-circles",
                "primitive": {
                    "type": "point",
                    "xyz_mm": [-61.9296, -16.7566, 188.685],
                    "sigma_mm": [0.02937, 0.00981, 0.06239],
                },
            },
            {
                "name": "red-circle-2",
                "xyz_mm": [62.4287, -12.6818, 185.1401],
                "left_px": [434.5512, 215.276],
                "right_px": [320.2882, 218.1638],
                "disparity_px": 94.6483,
                "dy_px": -0.0038,
                "kind": "red-circles",
                "primitive": {
                    "type": "point",
                    "xyz_mm": [62.4287, -12.6818, 185.1401],
                    "sigma_mm": [0.01094, 0.00823, 0.04914],
                },
            },
        ],
        "skew_ms": 0.0,
        "fps": 111.06,
        "closing_speed_mm_s": 33.354,
        "closing_speed_sigma_mm_s": 1.34,
        "time_to_contact_s": 3.7319,
        "time_to_contact_sigma_s": 0.1505,
        "motion": "approaching",
        "time_to_contact_reason": None,
        "distance_raw_mm": 124.4755,
        "drops": 0,
    }
