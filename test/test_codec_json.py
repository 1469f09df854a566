"""The codec's JSON: orjson where its text is certainly json.dumps', json elsewhere.

Every message must keep the text it always had (bags and ``ros2 topic echo`` show it):
``json.dumps(data, separators=(",", ":"), allow_nan=False)``; and decoding must read
exactly what json.loads reads (it is json.loads: orjson.loads reads integers beyond
64 bits as floats).
"""
from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schema_nodes import codec
from schema_nodes.schema import freeze

_REF = {"separators": (",", ":"), "allow_nan": False}

# Floats of every magnitude (orjson writes 1e-05 as 0.00001), text with non-ASCII, DEL and
# control characters (json.dumps escapes them), ints beyond 64 bits (orjson refuses them).
_float = st.floats(allow_nan=False, allow_infinity=False) | st.sampled_from(
    [1e-5, 1e-7, 1.5e-300, 5e-324, 1e16, 1e22, -0.0, 0.0001, 0.00012, 123456789012345680.0])
_text = st.text(max_size=8) | st.sampled_from(["\x7f", "é", "\u2028", "\x00\x1f\n", "null", "e-0.0000"])
_leaf = st.none() | st.booleans() | st.integers() | st.integers(min_value=2**63, max_value=2**70) | _float | _text
_key = _text | st.integers() | _float | st.booleans() | st.none()
_plain = st.recursive(_leaf, lambda c: st.lists(c, max_size=4) | st.dictionaries(_key, c, max_size=4),
                      max_leaves=16)


@settings(max_examples=800, deadline=None)
@given(_plain)
def test_plain_data_encodes_as_json_dumps(value):
    expected = json.dumps(value, **_REF)
    assert codec.dumps(value) == expected
    assert codec.dumps(freeze(value)) == expected
    assert codec.dumps(value, plain=False) == expected


def test_deep_nesting_and_exotic_types_fall_back_to_the_reference():
    deep = json.loads("[" * 300 + "]" * 300)       # deeper than orjson's limit of 254
    assert codec.dumps(deep) == json.dumps(deep, **_REF)

    class Level(float):
        pass

    class Name(str):
        pass
    value = {"x": Level(0.5), Name("n"): Name("v")}
    assert codec.dumps(value) == json.dumps(value, **_REF)
    for bad in ({"x": math.nan}, [math.inf], {1, 2}, {(1, 2): 3}):
        with pytest.raises((TypeError, ValueError)):
            codec.dumps(bad, plain=False)
    with pytest.raises(codec.CodecError, match="not JSON-able"):
        codec.encode_percept(1, "s", True, {"x": math.nan})


def test_decoding_errors_and_round_trip():
    with pytest.raises(codec.CodecError, match="bad JSON"):
        codec.decode_activation('{"tick": 1,')
    sender = "sensé\x7f"
    text = codec.encode_activation(3, sender, 1e-5)
    assert text == json.dumps({"tick": 3, "stamp": codec.stamp_s(3), "sender": sender, "level": 1e-5}, **_REF)
    assert codec.decode_activation(text) == codec.Activation(3, sender, 1e-5)
