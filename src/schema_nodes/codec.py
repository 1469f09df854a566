"""The only place that encodes and decodes the project's JSON messages and tick stamps.

Formats (docs/interfaces.md, "Schemas"):

- activation: ``{"tick": int, "stamp": float_s, "sender": str, "level": float}``
- suppression: ``{"tick", "stamp", "sender", "active": bool, "suppresses": [drive, ...]}``
- percept: ``{"tick", "stamp", "sender", "fired": bool, "percept": <json>}`` (+ memory
  ``"previous": {"tick", "percept"}``)
- drive in control: ``{"tick", "stamp", "drive": str|null, "competence": str|null}``

Text: every message is ``json.dumps(message, separators=(",", ":"), allow_nan=False)``
of its dict, as it always was (bags and ``ros2 topic echo`` show it); orjson makes that
text where it certainly is the same (see ``dumps``), json makes the rest.

Every ``decode_*`` raises :class:`CodecError` with a readable reason; callers in ROS
callbacks catch it and log through a :class:`LogLimiter`, so malformed input never
raises into the executor.
"""
import json
import math
import time
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, NamedTuple, Optional

import orjson

_isfinite = math.isfinite

TICK_NS = 64_000_000            # one control tick = 64 ms of simulated time
TICK_S = TICK_NS / 1e9
MAX_NAME = 256                  # longest schema / drive name accepted
MAX_CONTROL_CHARS = 16_384      # activation, suppression, drive-in-control messages
MAX_PERCEPT_CHARS = 1_000_000   # percepts (a camera line of 50-1000 pixels fits easily)
MAX_TICK = 2 ** 53              # beyond this a float stamp cannot hold the tick exactly


class CodecError(ValueError):
    """A message that does not follow the contract; the text says what is wrong."""


class Activation(NamedTuple):
    """One activation message: ``sender`` reports ``level`` for ``tick``."""
    tick: int
    sender: str
    level: float


class Suppression(NamedTuple):
    """One drive's suppression report for ``tick``."""
    tick: int
    sender: str
    active: bool
    suppresses: tuple


class Percept(NamedTuple):
    """A percept answer; ``previous`` is ``(tick, percept)`` for memories, else None."""
    tick: int
    sender: str
    fired: bool
    percept: Any
    previous: Optional[tuple]


class DriveInControl(NamedTuple):
    """Which drive (through which competence) commanded the wheels at ``tick``."""
    tick: int
    drive: Optional[str]
    competence: Optional[str]


# ---------------------------------------------------------------------------- ticks / stamps

def stamp_ns(tick: int) -> int:
    """Simulated time of ``tick`` in integer nanoseconds (exact: ``tick * 64 ms``)."""
    return int(tick) * TICK_NS


def stamp_s(tick: int) -> float:
    """Simulated time of ``tick`` in seconds (the JSON ``stamp`` field)."""
    return stamp_ns(tick) / 1e9


def to_time_msg(tick: int):
    """builtin_interfaces/Time of ``tick``."""
    from builtin_interfaces.msg import Time
    sec, nanosec = divmod(stamp_ns(tick), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def tick_of(stamp) -> int:
    """Tick of a stamp: a builtin_interfaces/Time, a Header, integer ns or float seconds.

    ``tick = round(stamp_ns / 64e6)``; raises CodecError for negative or non-finite stamps.
    """
    if hasattr(stamp, "stamp"):          # a std_msgs/Header
        stamp = stamp.stamp
    if hasattr(stamp, "sec") and hasattr(stamp, "nanosec"):
        ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    elif isinstance(stamp, bool):
        raise CodecError("stamp must be a time, not a bool")
    elif isinstance(stamp, int):
        ns = stamp
    elif isinstance(stamp, float):
        if not math.isfinite(stamp):
            raise CodecError(f"stamp {stamp!r} is not finite")
        ns = round(stamp * 1e9)
    else:
        raise CodecError(f"cannot read a tick from {type(stamp).__name__}")
    if ns < 0:
        raise CodecError(f"negative stamp {ns} ns")
    # Integer rounding (half up): exact for every tick, unlike float division.
    return (ns + TICK_NS // 2) // TICK_NS


# ---------------------------------------------------------------------------- field checks

def _load(text, limit: int, what: str) -> dict:
    if not isinstance(text, str):
        raise CodecError(f"{what}: expected a JSON string, got {type(text).__name__}")
    if len(text) > limit:
        raise CodecError(f"{what}: message of {len(text)} characters exceeds {limit}")
    try:
        data = json.loads(text)     # (orjson.loads reads ints beyond 64 bits as floats)
    except (ValueError, RecursionError) as err:
        raise CodecError(f"{what}: bad JSON ({err})") from None
    if not isinstance(data, dict):
        raise CodecError(f"{what}: expected a JSON object, got {type(data).__name__}")
    return data


def _tick(data: dict, what: str, key: str = "tick") -> int:
    value = data.get(key)
    if isinstance(value, bool) or not isinstance(value, int):
        raise CodecError(f"{what}: '{key}' must be an integer, got {value!r:.40}")
    if value < 0 or value > MAX_TICK:
        raise CodecError(f"{what}: '{key}' {value} out of range")
    return value


def _name(data: dict, what: str, key: str = "sender", optional: bool = False) -> Optional[str]:
    value = data.get(key)
    if value is None and optional:
        return None
    if not isinstance(value, str) or not value or len(value) > MAX_NAME:
        raise CodecError(f"{what}: '{key}' must be a non-empty string of at most {MAX_NAME} characters")
    return value


def _level(data: dict, what: str) -> float:
    value = data.get("level")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CodecError(f"{what}: 'level' must be a number, got {value!r:.40}")
    value = float(value)
    if not math.isfinite(value):
        raise CodecError(f"{what}: 'level' {value} is not finite")
    return value


def _bool(data: dict, what: str, key: str) -> bool:
    value = data.get(key)
    if not isinstance(value, bool):
        raise CodecError(f"{what}: '{key}' must be true or false, got {value!r:.40}")
    return value


def _frozen_mapping(value):
    """JSON encoder hook: a frozen mapping (schema.freeze) is encoded as the dict it views;
    frozen lists are tuples, which both encoders write as arrays anyway."""
    if type(value) is MappingProxyType or isinstance(value, Mapping):   # the ABC check is slow
        return dict(value)
    raise TypeError(f"Object of type {type(value).__name__} is not JSON serializable")


# The reference encoder: every message's text is json.dumps(data, separators=(",", ":"),
# allow_nan=False) of its dict (what users and bags have always seen). allow_nan=False: a
# NaN percept would be unreadable JSON for every other client. check_circular=False:
# a cyclic value ends in RecursionError, reported as not JSON-able.
_STDLIB = json.JSONEncoder(separators=(",", ":"), allow_nan=False, default=_frozen_mapping,
                           check_circular=False)

# orjson does the encoding where its text is certainly the reference's: plain JSON data,
# finite floats. Subclasses, dataclasses and datetimes go to the hook, which refuses them,
# and so to the reference encoder (json.dumps accepts int/str/list/dict subclasses).
_ORJSON_OPTIONS = (orjson.OPT_NON_STR_KEYS | orjson.OPT_PASSTHROUGH_SUBCLASS
                   | orjson.OPT_PASSTHROUGH_DATACLASS | orjson.OPT_PASSTHROUGH_DATETIME)
# Where orjson's text may differ: bytes json.dumps escapes (non-ASCII, DEL), and floats
# below 1e-4, which orjson writes 0.00001 / 1e-7 where json.dumps writes 1e-05 / 1e-07.
# Such a message (rare: names are ASCII, levels and stamps are not that small) is
# encoded by the reference encoder.


def dumps(data, plain: bool = True) -> str:
    """Compact JSON of ``data`` (plain or frozen), the same text as json.dumps of the thawed
    data with allow_nan=False. ``plain``: the caller knows ``data`` holds only JSON types
    with finite floats (orjson writes NaN as null instead of refusing it), and frozen
    mappings. Raises TypeError, ValueError or RecursionError for what is not JSON-able."""
    if plain:
        try:
            out = orjson.dumps(data, default=_frozen_mapping, option=_ORJSON_OPTIONS)
        except orjson.JSONEncodeError:
            pass                  # e.g. ints beyond 64 bits, nesting deeper than 254
        else:
            if out.isascii():
                text = out.decode("ascii")       # (str's "in" is ~8x faster than bytes')
                if "e-" not in text and "0.0000" not in text and "\x7f" not in text:
                    return text
    return _STDLIB.encode(data)


def check_level(level) -> float:
    """A finite float activation level, else CodecError."""
    return _level({"level": level}, "activation")


# ---------------------------------------------------------------------------- activation

def encode_activation(tick: int, sender: str, level: float) -> str:
    """Activation JSON; raises CodecError for a non-finite level."""
    if level.__class__ is not float or not _isfinite(level):   # (~40 calls a tick)
        level = check_level(level)
    tick = int(tick)
    return dumps({"tick": tick, "stamp": tick * TICK_NS / 1e9, "sender": sender, "level": level})


def decode_activation(text: str) -> Activation:
    """Parse and check an activation message."""
    data = _load(text, MAX_CONTROL_CHARS, "activation")
    return Activation(_tick(data, "activation"), _name(data, "activation"), _level(data, "activation"))


# ---------------------------------------------------------------------------- suppression

def encode_suppression(tick: int, sender: str, active: bool, suppresses) -> str:
    """Suppression JSON of one drive for one tick (the suppressed drives sorted)."""
    tick = int(tick)
    return dumps({"tick": tick, "stamp": stamp_s(tick), "sender": sender, "active": bool(active),
                   "suppresses": sorted(suppresses)})


def decode_suppression(text: str) -> Suppression:
    """Parse and check a suppression message."""
    what = "suppression"
    data = _load(text, MAX_CONTROL_CHARS, what)
    targets = data.get("suppresses")
    if not isinstance(targets, list) or not all(isinstance(t, str) and 0 < len(t) <= MAX_NAME for t in targets):
        raise CodecError(f"{what}: 'suppresses' must be a list of drive names")
    return Suppression(_tick(data, what), _name(data, what), _bool(data, what, "active"), tuple(targets))


# ---------------------------------------------------------------------------- percept

def encode_percept(tick: int, sender: str, fired: bool, percept, previous: Optional[tuple] = None,
                   plain: bool = False) -> str:
    """Percept JSON; ``previous=(tick, percept)`` for memories. CodecError if not JSON-able.

    ``plain=True``: the caller vouches that the values are plain JSON data with finite
    floats (schema.freeze_json checked them, or they came from json.loads); anything else
    is encoded by the reference encoder, which also decides what is JSON-able."""
    tick = int(tick)
    data = {"tick": tick, "stamp": stamp_s(tick), "sender": sender, "fired": bool(fired), "percept": percept}
    if previous is not None:
        data["previous"] = {"tick": int(previous[0]), "percept": previous[1]}
    try:
        text = dumps(data, plain)
    except (TypeError, ValueError, RecursionError) as err:   # RecursionError: a cyclic value
        raise CodecError(f"percept of {sender}: not JSON-able ({err})") from None
    if len(text) > MAX_PERCEPT_CHARS:
        raise CodecError(f"percept of {sender}: {len(text)} characters exceeds {MAX_PERCEPT_CHARS}")
    return text


def decode_percept(text: str) -> Percept:
    """Parse and check a percept (service message or percept topic)."""
    what = "percept"
    data = _load(text, MAX_PERCEPT_CHARS, what)
    if "percept" not in data:
        raise CodecError(f"{what}: missing 'percept'")
    previous = data.get("previous")
    if previous is not None:
        if not isinstance(previous, dict) or "percept" not in previous:
            raise CodecError(f"{what}: 'previous' must be an object with 'tick' and 'percept'")
        previous = (_tick(previous, what), previous["percept"])
    return Percept(_tick(data, what), _name(data, what), _bool(data, what, "fired"), data["percept"], previous)


# ---------------------------------------------------------------------------- drive in control

def encode_drive_in_control(tick: int, drive: Optional[str], competence: Optional[str]) -> str:
    """Drive-in-control JSON published by the actuator every tick."""
    tick = int(tick)
    return dumps({"tick": tick, "stamp": stamp_s(tick), "drive": drive, "competence": competence})


def decode_drive_in_control(text: str) -> DriveInControl:
    """Parse and check a drive-in-control message."""
    what = "drive_in_control"
    data = _load(text, MAX_CONTROL_CHARS, what)
    return DriveInControl(_tick(data, what), _name(data, what, "drive", optional=True),
                          _name(data, what, "competence", optional=True))


# ---------------------------------------------------------------------------- trial

def decode_trial(text: str) -> dict:
    """Parse ``/sim/trial``: ``{"trial", "seed", "start_tick", ...}`` (extra keys kept)."""
    what = "trial"
    data = _load(text, MAX_CONTROL_CHARS, what)
    trial = data.get("trial")
    if isinstance(trial, bool) or not isinstance(trial, (int, str)):
        raise CodecError(f"{what}: 'trial' must be an integer or string")
    _tick(data, what, "start_tick")
    return data


def trial_progress(trial, node: str, ready: int, waiting: str) -> dict:
    """A ``/sim/trial_ack`` progress note of a node that cannot ack ``trial`` yet: ``ready``
    of its start conditions hold (a count that only grows), ``waiting`` says for what (at
    most 300 characters). The ``"waiting"`` field tells it from an ack."""
    return {"trial": trial, "node": node, "ready": int(ready), "waiting": str(waiting)[:300]}


# ---------------------------------------------------------------------------- logging

class LogLimiter:
    """Rate-limited logging: one line per key per ``period`` seconds, counting the rest.

    Why: a flood of malformed messages must not turn into a flood of log lines that
    slows the executor; one clear line per kind of problem is enough.
    """

    def __init__(self, logger, period: float = 5.0):
        self._logger = logger
        self._period = period
        self._last = {}
        self._skipped = {}

    def warn(self, key, message: str) -> bool:
        """Log ``message`` unless ``key`` was logged less than ``period`` ago."""
        now = time.monotonic()
        last = self._last.get(key)
        if last is not None and now - last < self._period:
            self._skipped[key] = self._skipped.get(key, 0) + 1
            return False
        skipped = self._skipped.pop(key, 0)
        self._last[key] = now
        suffix = f" ({skipped} similar messages suppressed)" if skipped else ""
        self._logger.warning(message + suffix)
        return True
