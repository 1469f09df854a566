"""Benchmark of the message encoder (used by ``scripts/bench.py codec``): why orjson.

One tick's worth of messages of the foraging graph's kinds (activations, suppressions,
drive in control, percepts: a camera line, a position, a memory with its previous
value), each encoded by

- ``codec``: this codec (orjson where its text is json.dumps', json elsewhere);
- ``stdlib``: ``json.dumps(message, separators=(",", ":"), allow_nan=False)``, the text
  every message must keep;
- ``orjson_raw`` and ``msgspec``: the two candidate libraries' bare encoders (no checks),
  msgspec if installed.

Prints microseconds per tick and the ratios measured in the same run, and how many texts
equal json.dumps' on the tick's messages (``*_identical``) and on values where the
libraries' text differs (``*_hard_identical`` of ``hard_cases``: small and large floats,
non-ASCII, DEL, bool keys). orjson differs in fewer ways (only floats below 1e-4 and the
escapes), all detectable in its output; msgspec also writes 1e+16 as 1e16 and refuses
bool keys.
"""
from __future__ import annotations

import json
import math
import os
import time

from . import codec

_REF = {"separators": (",", ":"), "allow_nan": False}


def corpus(tick: int = 1234):
    """(kind, dict) of one tick's messages: what the codec's encode_* calls make."""
    stamp = codec.stamp_s(tick)
    camera = {"width": 120, "labels": [["landmark:north_east", "wall", "feeder"][i % 3] for i in range(120)],
              "rgb": [[(37 * i) % 256, (91 * i) % 256, (13 * i) % 256] for i in range(120)]}
    position = {"x": 0.4137251, "y": -0.2839117, "yaw": 2.0345871, "fix": True,
                "landmarks": {"north_east": {"bearing": 0.3121, "u": 41.5}, "north_west": {"bearing": -0.7712, "u": 88.25}}}
    memory = {"x": -0.52, "y": 0.61, "seen_at": 1201}
    messages = [("activation", {"tick": tick, "stamp": stamp, "sender": f"schema_{i}", "level": [1.0, 0.0, 0.5][i % 3]})
                for i in range(40)]
    messages += [("suppression", {"tick": tick, "stamp": stamp, "sender": f"drive_{i}", "active": i % 2 == 0,
                                  "suppresses": sorted(f"drive_{j}" for j in range(i))}) for i in range(5)]
    messages.append(("drive_in_control", {"tick": tick, "stamp": stamp, "drive": "hunger", "competence": "approach"}))
    for name, percept in (("camera_sense", camera), ("position_sense", position), ("obstacle_sense", [0.02, None])):
        messages.append(("percept", {"tick": tick, "stamp": stamp, "sender": name, "fired": True, "percept": percept}))
    messages.append(("memory", {"tick": tick, "stamp": stamp, "sender": "feeder_memory", "fired": True,
                                "percept": memory, "previous": {"tick": tick - 1, "percept": memory}}))
    return messages


HARD = [1e-5, 1e-7, 1e16, 1.5e300, "é", "\x7f", {True: 1}, {None: 2}, {1.5: 3}, 2 ** 64,
        {"tick": 7, "level": 2.5e-06}]


def _codec_call(kind, m):
    """The codec call that makes message ``m`` (as the schema nodes call it)."""
    if kind == "activation":
        return lambda: codec.encode_activation(m["tick"], m["sender"], m["level"])
    if kind == "suppression":
        return lambda: codec.encode_suppression(m["tick"], m["sender"], m["active"], tuple(m["suppresses"]))
    if kind == "drive_in_control":
        return lambda: codec.encode_drive_in_control(m["tick"], m["drive"], m["competence"])
    prev = m.get("previous")
    previous = None if prev is None else (prev["tick"], prev["percept"])
    return lambda: codec.encode_percept(m["tick"], m["sender"], True, m["percept"], previous, plain=True)


def _same(dumps, value) -> bool:
    try:
        return dumps(value) == json.dumps(value, **_REF)
    except (TypeError, ValueError):
        return False


def _per_tick_us(calls, repeats: int, rounds: int = 5) -> float:
    """Best of ``rounds`` of the mean time of one pass over ``calls`` [us]."""
    best = math.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(repeats):
            for call in calls:
                call()
        best = min(best, (time.perf_counter() - t0) / repeats)
    return best * 1e6


def run(repeats: int = 2000) -> dict:
    messages = corpus()
    expected = [json.dumps(m, **_REF) for _, m in messages]
    encoders = {
        "codec": [_codec_call(k, m) for k, m in messages],
        "stdlib": [lambda m=m: json.dumps(m, **_REF) for _, m in messages],
    }
    import orjson
    encoders["orjson_raw"] = [lambda m=m: orjson.dumps(m).decode() for _, m in messages]
    hard = {"codec": codec.dumps, "stdlib": lambda v: json.dumps(v, **_REF),
            "orjson_raw": lambda v: orjson.dumps(v, option=orjson.OPT_NON_STR_KEYS).decode()}
    try:
        import msgspec
        enc = msgspec.json.Encoder()
        encoders["msgspec"] = [lambda m=m: enc.encode(m).decode() for _, m in messages]
        hard["msgspec"] = lambda v: enc.encode(v).decode()
    except ImportError:
        pass
    out = {"messages_per_tick": len(messages), "loadavg_1min": round(os.getloadavg()[0], 2)}
    for name, calls in encoders.items():
        out[f"{name}_identical"] = sum(call() == text for call, text in zip(calls, expected))
    for name, dumps in hard.items():
        out[f"{name}_hard_identical"] = f"{sum(_same(dumps, v) for v in HARD)}/{len(HARD)}"
    # Interleaved rounds: every encoder sees the same machine load.
    times = {name: [] for name in encoders}
    for _ in range(3):
        for name, calls in encoders.items():
            times[name].append(_per_tick_us(calls, repeats // 3))
    for name in encoders:
        out[f"{name}_us_per_tick"] = round(min(times[name]), 1)
    base = out["codec_us_per_tick"]
    for name in encoders:
        if name != "codec":
            out[f"{name}_over_codec"] = round(out[f"{name}_us_per_tick"] / base, 2)
    return out
