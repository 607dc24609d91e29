"""The measurement schema: the dict, the validator, the encoder, and the documented example."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from stereodist.errors import InputError
from stereodist.outputs.schema import (
    MEASUREMENT_SCHEMA,
    SCHEMA_NAME,
    SchemaError,
    example_measurement,
    schema_errors,
    to_json,
    validate,
)

DOC = Path(__file__).resolve().parents[2] / "docs" / "stream-schema.md"


def test_example_is_valid_and_round_trips_through_json():
    msg = example_measurement()
    validate(msg)
    assert json.loads(to_json(msg)) == msg


MUTATIONS = [
    (lambda m: m.pop("state"), "missing required field 'state'"),
    (lambda m: m.update(schema="stereodist.measurement/2"), "schema: must be"),
    (lambda m: m.update(frame=-2), "frame: -2 is below the minimum -1"),
    (lambda m: m.update(frame=True), "frame: expected integer, got bool"),
    (lambda m: m.update(frame=1.5), "frame: expected integer"),
    (lambda m: m.update(distance_mm="63"), "distance_mm: expected number or null"),
    (lambda m: m.update(state="OK"), "not one of"),
    (
        lambda m: m["targets"][1].update(xyz_mm=[1.0, 2.0]),
        r"targets\[1\]\.xyz_mm: expected at least 3",
    ),
    (lambda m: m["targets"][0].pop("name"), r"targets\[0\]: missing required field 'name'"),
    (lambda m: m.update(reasons=["ok", 3]), r"reasons\[1\]: expected string"),
    (lambda m: m.update(distance_mm=None), "distance_mm: expected number, got NoneType"),
    (lambda m: m.update(state="INVALID"), "distance_mm: expected null, got float"),
    (lambda m: m.update(state="DEGRADED"), "reasons: expected at least 1 items"),
    (lambda m: m.update(latency_ms=-0.5), "latency_ms: -0.5 is below the minimum 0"),
    (
        lambda m: m.update(latency_ms=float("nan")),
        "latency_ms: expected number or null, got non-finite",
    ),
]


@pytest.mark.parametrize(("mutate", "expected"), MUTATIONS)
def test_each_violation_is_named(mutate, expected):
    msg = example_measurement()
    mutate(msg)
    assert schema_errors(msg), "mutation should make the message invalid"
    with pytest.raises(SchemaError, match=expected):
        validate(msg)


def test_a_standard_json_schema_validator_agrees(message_factory):
    jsonschema = pytest.importorskip("jsonschema")
    jsonschema.Draft202012Validator.check_schema(MEASUREMENT_SCHEMA)
    v = jsonschema.Draft202012Validator(MEASUREMENT_SCHEMA)
    good = [example_measurement(), message_factory(3, state="INVALID")]
    for msg in good:
        assert not list(v.iter_errors(msg)) and not schema_errors(msg)
    for mutate, _ in MUTATIONS:
        msg = example_measurement()
        mutate(msg)
        if any(isinstance(x, float) and x != x for x in msg.values()):
            continue  # NaN: JSON cannot carry it, so JSON Schema does not define it
        assert list(v.iter_errors(msg)), "jsonschema accepts what validate() rejects"
        assert schema_errors(msg)


def test_invalid_state_without_distance_is_valid_message(message_factory):
    msg = message_factory(7, state="INVALID")
    validate(msg)
    # a watchdog alarm before any pair arrived
    validate({**msg, "frame": -1, "t_capture_s": None, "latency_ms": None, "targets": []})
    # unknown extra fields are allowed (consumers ignore them)
    validate({**msg, "x_debug": {"anything": 1}})


def test_encoder_refuses_nan_instead_of_emitting_it():
    msg = example_measurement()
    msg["distance_mm"] = float("nan")
    with pytest.raises(InputError, match="use null"):
        to_json(msg)


def test_numpy_values_encode():
    np = pytest.importorskip("numpy")
    msg = example_measurement()
    msg["targets"][0]["xyz_mm"] = np.array([1.0, 2.0, 3.0])
    msg["frame"] = np.int64(5)
    back = json.loads(to_json(msg))
    assert back["targets"][0]["xyz_mm"] == [1.0, 2.0, 3.0] and back["frame"] == 5
    validate(back)


def test_schema_dict_is_json_and_documented():
    # the dict is plain JSON (publishable as-is), and the doc shows the same version
    json.dumps(MEASUREMENT_SCHEMA)
    text = DOC.read_text()
    assert SCHEMA_NAME in text
    # every JSON example block of the doc that claims the schema is valid
    blocks = re.findall(r"```json\n(.*?)```", text, flags=re.S)
    examples = [json.loads(b) for b in blocks if SCHEMA_NAME in b and '"frame"' in b]
    assert examples, "docs/stream-schema.md has no example message"
    for ex in examples:
        validate(ex)
    # every property of the schema is described in the doc's field table
    for key in MEASUREMENT_SCHEMA["properties"]:
        assert f"`{key}`" in text, f"field {key} not documented"
