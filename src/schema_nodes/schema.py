"""The schema base class and its six kinds (paper section 4).

A schema receives activation; when the summed weighted activation reaches its threshold
it requests the percepts it needs and decides, in :meth:`Schema.evaluate`, whether it
*fires* (returns a JSON-able percept) or not (returns None).

Only :class:`Memory` keeps state between ticks, and it does so through the framework
(``evaluate(ctx, state) -> new_state``), never on the instance: every schema instance is
frozen once constructed (``setattr`` raises) and ``evaluate`` gets a fresh read-only
context each tick, so no other kind can carry anything from one tick to the next.
"""
import importlib
import json
import math
from itertools import chain
from types import MappingProxyType
from typing import Any, Mapping, Optional

from . import codec

KINDS = ("sensor", "sense", "memory", "drive", "competence", "actuator")


class SchemaStateError(AttributeError):
    """Raised when code tries to store something on a (frozen) schema instance."""


# Exact types that freeze() returns as they are; checked with ``type(v) in`` because
# isinstance against typing.Mapping goes through a slow __subclasscheck__ (freeze runs on
# every percept of every tick).
_LEAF_TYPES = frozenset({str, int, float, bool, type(None)})


def freeze(value):
    """Deep read-only copy of JSON-like data (dict -> mapping proxy, list -> tuple)."""
    t = type(value)
    if t in _LEAF_TYPES:                                                # fast path: most leaves
        return value
    leaves = _LEAF_TYPES
    if t is dict or t is MappingProxyType:
        return MappingProxyType({k: v if type(v) in leaves else freeze(v) for k, v in value.items()})
    if t is list or t is tuple:
        # An exact tuple of leaves is already read-only: kept as it is (camera pixels).
        return tuple([v if type(v) in leaves
                      else v if type(v) is tuple and leaves.issuperset(map(type, v))
                      else freeze(v) for v in value])
    # Subclasses (numpy floats, named tuples, other Mappings): the general rules.
    if isinstance(value, (str, int, float, bool)):
        return value
    if isinstance(value, Mapping):
        return MappingProxyType({k: freeze(v) for k, v in value.items()})
    if isinstance(value, (list, tuple)):
        return tuple(freeze(v) for v in value)
    return value


class NotSure(Exception):
    """freeze_json cannot tell cheaply that json.dumps would accept the value."""


_INF = float("inf")
_LEAF_INTS = frozenset({int})
_TUPLE_ONLY = frozenset({tuple})


def freeze_json(value):
    """``(freeze(value), bound)`` for plain JSON data, where ``bound`` is an upper bound of
    the length of ``json.dumps(value)``; raises :class:`NotSure` for anything that is not
    certainly accepted by ``json.dumps(value, allow_nan=False)`` (other types, subclasses,
    non-finite floats, odd keys, very deep or circular data).

    Why: the framework must refuse percepts that are not JSON-able, but encoding each one
    only to check it costs more than the freeze walk, which can check on the way.
    """
    try:
        return _freeze_json(value)
    except RecursionError:
        raise NotSure() from None


def _freeze_json(value):
    t = type(value)
    if t is str:
        return value, 12 * len(value) + 2          # worst case: every char a \uXXXX pair
    if t is int:
        return value, value.bit_length() // 3 + 3
    if t is float:
        if value != value or value == _INF or value == -_INF:
            raise NotSure()
        return value, 25
    if t is bool or value is None:
        return value, 5
    if t is dict:
        out, bound = {}, 2 + len(value)
        for k, v in value.items():
            kt = type(k)
            if kt is str:
                bound += 12 * len(k) + 3
            elif kt is int:
                bound += k.bit_length() // 3 + 5
            elif kt is float and k == k and k != _INF and k != -_INF:
                bound += 27
            elif kt is bool or k is None:
                bound += 7
            else:
                raise NotSure()
            vt = type(v)
            # The leaves inline (the same bounds as the calls below would give).
            if vt is float and v == v and v != _INF and v != -_INF:
                out[k] = v
                bound += 25
            elif vt is str:
                out[k] = v
                bound += 12 * len(v) + 2
            elif vt is bool or v is None:
                out[k] = v
                bound += 5
            else:
                out[k], b = _freeze_json(v)
                bound += b
        return MappingProxyType(out), bound
    if t is list or t is tuple:
        n = len(value)
        if n and _TUPLE_ONLY.issuperset(map(type, value)):
            # All exact tuples; of ints only (camera pixels): checked in a few C passes.
            flat = list(chain.from_iterable(value))
            if _LEAF_INTS.issuperset(map(type, flat)):
                top = max(max(flat), -min(flat)) if flat else 0
                return tuple(value), 2 + 3 * n + len(flat) * (top.bit_length() // 3 + 4)
        items, bound = [], 2 + n
        for v in value:
            vt = type(v)
            if vt is int:
                items.append(v)
                bound += v.bit_length() // 3 + 3
            elif vt is float and v == v and v != _INF and v != -_INF:
                items.append(v)
                bound += 25
            elif vt is bool or v is None:
                items.append(v)
                bound += 5
            elif vt is tuple and _LEAF_INTS.issuperset(map(type, v)):
                items.append(v)                      # e.g. (r, g, b): ints only, read-only
                bound += 2 + len(v) * (max(map(int.bit_length, v), default=0) // 3 + 4)
            else:
                f, b = _freeze_json(v)
                items.append(f)
                bound += b
        return tuple(items), bound
    raise NotSure()



def thaw(value):
    """Inverse of :func:`freeze`: plain dicts and lists again (JSON-able)."""
    t = type(value)
    if t in _LEAF_TYPES:
        return value
    if t is MappingProxyType or t is dict or (t is not tuple and isinstance(value, Mapping)):
        return {k: thaw(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return [thaw(v) for v in value]
    return value


class _Frozen(type):
    """Metaclass: freezes every instance after the *whole* constructor chain has run.

    Why a metaclass: subclasses may set attributes in their own ``__init__`` (after
    ``super().__init__``); freezing in the base ``__init__`` would forbid that.
    """

    def __call__(cls, *args, **kwargs):
        instance = super().__call__(*args, **kwargs)
        object.__setattr__(instance, "_frozen", True)
        return instance


class Context:
    """Read-only view of one tick, handed to :meth:`Schema.evaluate`.

    Attributes: ``tick``, ``time`` (s since trial start), ``stamp`` (s of simulated
    time), ``level`` (summed weighted activation), ``levels`` (sender -> raw level),
    ``weights`` (sender -> edge weight), ``params``, ``robot``, ``name``, ``inputs``
    (sensors: key -> ROS message of this tick). :meth:`percept` returns a source's
    percept (None if it did not fire or did not answer). ``percepts_frozen=True`` promises
    that every percept value is already the output of :func:`freeze`.
    """

    # Its attributes (an instance __dict__, not slots: Context.settled fills it in one
    # update instead of 13 guarded attribute sets, once per schema and tick).
    FIELDS = ("tick", "time", "stamp", "level", "levels", "weights", "params", "robot",
              "name", "inputs", "warn", "_percepts", "_sealed")

    def __init__(self, *, tick: int, start_tick: int = 0, level: float = 0.0, levels=None, weights=None,
                 params=None, robot: str = "", name: str = "", percepts=None, inputs=None, warn=None,
                 percepts_frozen: bool = False):
        setter = object.__setattr__
        setter(self, "tick", int(tick))
        setter(self, "stamp", codec.stamp_s(tick))
        setter(self, "time", (int(tick) - int(start_tick)) * codec.TICK_S)
        setter(self, "level", float(level))
        # A mapping proxy is taken as it is (the framework hands over views of dicts nobody
        # changes any more); anything else is copied into one.
        setter(self, "levels", levels if type(levels) is MappingProxyType else MappingProxyType(dict(levels or {})))
        setter(self, "weights", weights if type(weights) is MappingProxyType else MappingProxyType(dict(weights or {})))
        setter(self, "params", params if isinstance(params, MappingProxyType) else freeze(params or {}))
        setter(self, "robot", robot)
        setter(self, "name", name)
        setter(self, "inputs", inputs if type(inputs) is MappingProxyType else MappingProxyType(dict(inputs or {})))
        # warn(message): rate-limited warning in the node's log (print outside ROS).
        setter(self, "warn", warn or (lambda message: print("warning:", message)))
        # percepts_frozen: the caller hands over values it froze once where they were made
        # (SchemaNode does), so a percept read by several schemas is not copied for each.
        setter(self, "_percepts", MappingProxyType(dict(percepts or {}) if percepts_frozen else
                                                   {k: freeze(v) for k, v in (percepts or {}).items()}))
        setter(self, "_sealed", True)

    @classmethod
    def settled(cls, tick: int, start_tick: int, level: float, levels, weights, params, robot: str, name: str,
                percepts, inputs, warn) -> "Context":
        """The framework's context of a settled tick: ``Context(tick=..., ...,
        percepts_frozen=True)`` with ``levels``, ``weights`` and ``inputs`` already mapping
        proxies (anything else goes through the constructor), built without its keyword
        handling (once per schema and tick)."""
        if not (type(levels) is MappingProxyType and type(weights) is MappingProxyType
                and type(inputs) is MappingProxyType and type(params) is MappingProxyType and warn is not None):
            return cls(tick=tick, start_tick=start_tick, level=level, levels=levels, weights=weights, params=params,
                       robot=robot, name=name, percepts=percepts, inputs=inputs, warn=warn, percepts_frozen=True)
        self = object.__new__(cls)
        tick = int(tick)
        self.__dict__.update({
            "tick": tick, "stamp": tick * codec.TICK_NS / 1e9,              # codec.stamp_s(tick)
            "time": (tick - int(start_tick)) * codec.TICK_S, "level": float(level), "levels": levels,
            "weights": weights, "params": params, "robot": robot, "name": name, "inputs": inputs, "warn": warn,
            "_percepts": MappingProxyType(dict(percepts or {})), "_sealed": True})
        return self

    def __setattr__(self, key, value):
        raise SchemaStateError(f"the tick context is read-only (tried to set {key!r})")

    def percept(self, name: str, default=None):
        """Percept of schema ``name`` this tick (read-only), ``default`` if none."""
        value = self._percepts.get(name)
        return default if value is None else value

    def weighted(self, name: str) -> float:
        """Weighted activation received from ``name`` this tick (0 if silent)."""
        return self.levels.get(name, 0.0) * self.weights.get(name, 0.0)

    def __repr__(self):
        return f"Context(tick={self.tick}, level={self.level}, levels={dict(self.levels)})"


class Schema(metaclass=_Frozen):
    """Base of every schema: a name, a threshold, an output level and parameters.

    ``defaults`` (class attribute) holds the parameters and their default values;
    ``params`` passed to the constructor override them per instance. ``weight`` is the
    level this schema sends to its receivers when it fires (the receivers' edge weights
    multiply it).
    """

    kind = "schema"
    default_threshold = 1.0
    defaults: Mapping[str, Any] = {}

    def __init__(self, name: str, threshold: Optional[float] = None, weight: float = 1.0,
                 params: Optional[Mapping[str, Any]] = None):
        if not isinstance(name, str) or not name.isidentifier():
            # Names become ROS node and topic names: letters, digits, underscores.
            raise ValueError(f"schema name {name!r} must be a non-empty identifier (letters, digits, _)")
        threshold = self.default_threshold if threshold is None else float(threshold)
        if not math.isfinite(threshold) or not math.isfinite(float(weight)):
            raise ValueError(f"schema {name}: threshold and weight must be finite")
        unknown = set(params or {}) - set(self.defaults)
        if unknown and self.defaults is not None and not getattr(self, "open_params", False):
            raise ValueError(f"schema {name}: unknown parameters {sorted(unknown)} "
                             f"(known: {sorted(self.defaults)})")
        merged = dict(self.defaults)
        merged.update(params or {})
        json.dumps(merged)  # parameters must be data, so a child process can rebuild us
        set_ = object.__setattr__
        set_(self, "name", name)
        set_(self, "threshold", threshold)
        set_(self, "weight", float(weight))
        set_(self, "params", freeze(merged))

    def warm_up(self) -> None:
        """Load now what the first evaluation would load (compiled kernels, lazy imports).
        A schema node calls it before it acknowledges its first trial, so the first tick
        costs what any tick does: on a busy machine a first tick that loads seconds of code
        in each process would run into the receivers' last-resort timeouts. Default: nothing."""

    def __setattr__(self, key, value):
        if getattr(self, "_frozen", False):
            raise SchemaStateError(
                f"schema {self.name!r} ({type(self).__name__}) cannot store {key!r}: only memory "
                "schemas keep state between ticks, and they return it from evaluate()")
        object.__setattr__(self, key, value)

    def __delattr__(self, key):
        raise SchemaStateError(f"schema {self.name!r} is frozen")

    # ------------------------------------------------------------------ behaviour
    def evaluate(self, ctx: Context):
        """Return a JSON-able percept to fire, or None not to fire. Default: fire with {}."""
        return {}

    # ------------------------------------------------------------------ data form
    def to_dict(self) -> dict:
        """This schema as data: class dotted path, name, threshold, weight, params."""
        cls = type(self)
        return {"class": f"{cls.__module__}.{cls.__qualname__}", "name": self.name,
                "threshold": self.threshold, "weight": self.weight, "params": thaw(self.params)}

    @staticmethod
    def from_dict(data: Mapping) -> "Schema":
        """Rebuild a schema from :meth:`to_dict` output (imports its class)."""
        module_name, _, class_name = data["class"].rpartition(".")
        cls = importlib.import_module(module_name)
        for part in class_name.split("."):
            cls = getattr(cls, part)
        if not (isinstance(cls, type) and issubclass(cls, Schema)):
            raise TypeError(f"{data['class']} is not a Schema class")
        return cls(data["name"], threshold=data.get("threshold"), weight=data.get("weight", 1.0),
                   params=data.get("params"))

    def __repr__(self):
        return f"{type(self).__name__}({self.name!r}, threshold={self.threshold})"


class Sensor(Schema):
    """Wraps simulator topics of one robot; triggered by them, not by activation.

    ``inputs`` maps a key to ``(relative topic, message type)``; the sensor settles tick k
    once every input of tick k arrived, and ``ctx.inputs[key]`` holds those messages.
    The topic name may use ``{param}`` placeholders filled from ``params``.
    """

    kind = "sensor"
    default_threshold = 0.0
    inputs: Mapping[str, tuple] = {}

    def input_topics(self) -> dict:
        """key -> (topic, type) with parameter placeholders filled in."""
        return {key: (topic.format(**self.params), mtype) for key, (topic, mtype) in self.inputs.items()}

    def evaluate(self, ctx: Context):
        """Default: fire with nothing; subclasses convert ``ctx.inputs`` into a percept."""
        return {}


class Sense(Schema):
    """Abstracts sensor data (obstacle ahead, feeder visible, position). Stateless."""

    kind = "sense"


class Memory(Schema):
    """The only kind that keeps state between ticks (a deictic variable).

    ``evaluate(ctx, state)`` gets the JSON-able state as of the end of the previous tick
    (None initially and after a trial reset) and returns the new state: the memory fires
    iff it is not None, and its percept is the new state. Returning None keeps the old
    state (not firing); return :attr:`FORGET` to clear it.

    Double-buffered: a requester that this memory precedes in the activation graph sees the
    state as of the end of this tick; any other requester sees the state as of the end of
    the previous tick (the ``previous`` field), so no answer depends on timing.
    """

    kind = "memory"
    FORGET = "__schema_nodes_forget__"

    def evaluate(self, ctx: Context, state):  # noqa: D102 - documented on the class
        return None


class Drive(Schema):
    """The unique, unsharable representative of one layer; may suppress other drives.

    It evaluates only when not suppressed and above threshold; firing = active this tick.
    A drive with threshold 0 evaluates every tick it is reached.
    """

    kind = "drive"


class Competence(Schema):
    """A high-level action; its percept is a wheel command ``{"linear", "angular"}``."""

    kind = "competence"


class Actuator(Schema):
    """Wraps a command topic; evaluated every tick (threshold 0) once its sources settled.

    :meth:`evaluate` returns the command as JSON-able data (its percept);
    :meth:`outputs` declares the ROS topics and :meth:`messages` converts a command into
    messages for them. Its activation sources are competences; the framework fetches
    the percepts of those that fired.
    """

    kind = "actuator"
    default_threshold = 0.0

    def outputs(self) -> dict:
        """topic -> message type published every tick."""
        return {}

    def messages(self, command, tick: int) -> dict:
        """topic -> message for ``command`` at ``tick``."""
        return {}

    def winner(self, ctx: Context) -> Optional[str]:
        """The competence in control: firing, highest weighted activation (ties: name)."""
        best = None
        for name in sorted(ctx.levels):
            value = ctx.weighted(name)
            if value > 0 and ctx.percept(name) is not None and (best is None or value > best[0]):
                best = (value, name)
        return None if best is None else best[1]


KIND_CLASSES = {cls.kind: cls for cls in (Sensor, Sense, Memory, Drive, Competence, Actuator)}


def kind_of(schema: Schema) -> str:
    """The kind name of a schema instance ("sensor", ..., "actuator")."""
    if schema.kind not in KIND_CLASSES:
        raise TypeError(f"{schema!r} derives from none of the six kinds {KINDS}")
    return schema.kind
