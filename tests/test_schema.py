import math

import msgpack
import pytest

from shared import schema
from tests.samples import examples


@pytest.mark.parametrize("name", sorted(examples()))
def test_every_message_round_trips(name):
    msg = examples()[name]
    again = schema.decode(schema.encode(msg), type(msg), "k")
    assert again == msg


def test_every_message_type_has_an_example():
    assert {cls.__name__ for cls in schema.MESSAGE_TYPES} == set(examples())


def test_messages_are_msgpack_maps_with_a_version():
    raw = msgpack.unpackb(schema.encode(examples()["Command"]))
    assert isinstance(raw, dict) and raw["v"] == schema.SCHEMA_VERSION


def _mutated(name, **changes) -> bytes:
    raw = msgpack.unpackb(schema.encode(examples()[name]))
    for key, value in changes.items():
        if value is KeyError:
            raw.pop(key)
        else:
            raw[key] = value
    return msgpack.packb(raw)


@pytest.mark.parametrize("payload, cls, field, fault", [
    (b"\xc1\xff\x00garbage", schema.Command, "<payload>", "not msgpack"),
    (msgpack.packb([1, 2, 3]), schema.Command, "<root>", "Expected `object`"),
    (_mutated("Command", linear_mps="fast"), schema.Command, "linear_mps", "Expected `float`"),
    (_mutated("Command", linear_mps=KeyError), schema.Command, "linear_mps", "missing required field"),
    (_mutated("Command", linear_mps=math.nan), schema.Command, "linear_mps", ""),
    (_mutated("Command", linear_mps=99.0), schema.Command, "linear_mps", "<="),
    (_mutated("LaneEstimate", heading_rad=math.inf), schema.LaneEstimate, "heading_rad", "finite"),
    (_mutated("Image", data=bytes(23)), schema.Image, "data", "needs 24 bytes, got 23"),
    (_mutated("Image", encoding="png"), schema.Image, "encoding", "Invalid enum value"),
    (_mutated("CameraInfo", K=[1.0] * 8), schema.CameraInfo, "K", "length"),
    (_mutated("Target", box={"x0": 5, "y0": 0, "x1": 1, "y1": 1}), schema.Target, "box", "out of order"),
    (_mutated("Command", v=99), schema.Command, "v", "newer"),
])
def test_malformed_input_raises_one_clear_error(payload, cls, field, fault):
    with pytest.raises(schema.SchemaError) as info:
        schema.decode(payload, cls, "duckiefollow/follower/planner/cmd")
    err = info.value
    assert err.key == "duckiefollow/follower/planner/cmd"
    assert err.field == field, str(err)
    assert fault in err.fault, str(err)
    assert err.key in str(err) and field in str(err)


def test_oversize_payload_is_refused_before_decoding():
    with pytest.raises(schema.SchemaError, match="exceeds"):
        schema.decode(bytes(schema.MAX_PAYLOAD_BYTES + 1), schema.Image, "k")


def test_jpeg_image_must_look_like_a_jpeg():
    with pytest.raises(schema.SchemaError, match="JPEG"):
        schema.decode(_mutated("Image", encoding="jpeg", data=b"nope"), schema.Image, "k")


def test_unknown_fields_are_ignored_so_newer_writers_stay_readable():
    payload = _mutated("Command", some_future_field=[1, 2])
    assert schema.decode(payload, schema.Command).linear_mps == examples()["Command"].linear_mps


def test_old_payload_missing_optional_fields_decodes_with_defaults():
    payload = _mutated("LaneEstimate", confidence=KeyError, status=KeyError)
    msg = schema.decode(payload, schema.LaneEstimate)
    assert msg.confidence == 0.0 and msg.status == "ok"


def test_constructing_a_nan_command_in_code_fails_too():
    with pytest.raises(ValueError, match="finite"):
        schema.LaneEstimate(valid=True, lateral_offset_m=math.nan)
