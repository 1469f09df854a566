"""What one schema does with a settled tick, without any transport (no ROS).

:class:`SchemaCore` is the paper's semantics of one schema at one tick: given the tick's
activation, suppression, percepts and inputs (a :class:`~schema_nodes.tick.Evaluate`), it
runs ``evaluate``, decides whether the schema *fires*, makes the frozen percept every
reader shares and keeps a memory's state (double-buffered). It returns an
:class:`Outcome`: the level its receivers get and what there is to send. The ROS node
(node.py) and the plain loop (plain.py) both use it, so both settle a tick the same way.
"""
import json
import traceback
from types import MappingProxyType
from typing import Any, NamedTuple, Optional

from . import codec
from .schema import Context, Memory, NotSure, freeze, freeze_json, kind_of

# Longest percept message around the percept itself: {"tick":..,"stamp":..,"sender":"",
# "fired":false,"percept":} with the largest tick and stamp (the sender is added apart).
_ENVELOPE = 120


# Integers json.dumps writes without its digit limit, and JSON readers take exactly.
_INT_LIMIT = 1 << 63


def _json_copy(value):
    """(json.loads(json.dumps(value)), freeze of that, a bound of its JSON length) for plain
    JSON data whose mapping keys are all strings and whose ints fit 64 bits; NotSure for
    anything else (json.dumps would turn other keys into strings, or refuse the value)."""
    frozen, bound = freeze_json(value)
    return _thaw_checked(frozen), frozen, bound


def _thaw_checked(frozen):
    t = type(frozen)
    if t is MappingProxyType:
        out = {}
        for k, v in frozen.items():
            if type(k) is not str:
                raise NotSure()
            out[k] = _thaw_checked(v)
        return out
    if t is tuple:
        return [_thaw_checked(v) for v in frozen]
    if t is int and not -_INT_LIMIT <= frozen < _INT_LIMIT:
        raise NotSure()
    return frozen


def raised_at(err: BaseException) -> str:
    """'file:line' where user code raised (the innermost frame of the traceback)."""
    frames = traceback.extract_tb(err.__traceback__)
    return f"{frames[-1].filename}:{frames[-1].lineno}" if frames else "<unknown>"


class Outcome(NamedTuple):
    """A settled tick of one schema."""
    tick: int
    fired: bool
    level: float           # what each receiver gets (the schema's weight if it fired, else 0)
    result: Any            # what evaluate() returned (an actuator's command)


class SchemaCore:
    """One schema across a trial: settles its ticks in order and holds its percept answer.

    ``warn(message)``: the context's rate-limited warning (for schema code); ``log(key,
    message)``: the framework's own warnings (a raising or non-JSON schema).
    The answer (:attr:`answer`, a frozen :class:`codec.Percept`) is what every reader of
    the settled tick gets; :meth:`answer_text` is its JSON, made once, on demand.
    """

    def __init__(self, schema, robot: str, weights, warn, log):
        self.schema = schema
        self._name = schema.name          # a schema is frozen: its name never changes
        self.kind = kind_of(schema)
        self.robot = robot
        self._weights = MappingProxyType(dict(weights))
        self._warn = warn
        self._log = log
        self.reset(None)

    @property
    def name(self) -> str:
        return self._name

    def reset(self, start_tick: Optional[int]) -> None:
        """A new trial starting at ``start_tick`` (None: before the first): no answer, no state."""
        before = -1 if start_tick is None else start_tick - 1
        self.start_tick = start_tick or 0
        self.state = None                 # memory only: its state at the end of `settled`
        self._state_frozen = None         # freeze(state), made once per change
        self.settled = before
        self.fired = False
        previous = (max(before - 1, 0), None) if self.kind == "memory" else None
        self.answer = codec.Percept(max(before, 0), self._name, False, None, previous)
        self._text = None
        self._plain = None                # (tick, fired, value, previous) checked JSON data, encoded on demand
        self._state_bound = None          # memory only: freeze_json's length bound of the state, if known

    def answer_text(self) -> str:
        """The answer as JSON (what get_percept and the percept topic send)."""
        if self._text is None:
            if self._plain is not None:
                # The plain value the schema returned (checked JSON data) encodes to the
                # same text as its frozen copy, without the encoder's hook per mapping.
                tick, fired, value, previous = self._plain
                self._text = codec.encode_percept(tick, self._name, fired, value, previous, plain=True)
            else:
                a = self.answer       # frozen values: the codec encodes them as they are
                self._text = codec.encode_percept(a.tick, a.sender, a.fired, a.percept, a.previous)
        return self._text

    # ------------------------------------------------------------------ one tick
    def settle(self, ev) -> Outcome:
        """Settle tick ``ev.tick`` (a :class:`~schema_nodes.tick.Evaluate`)."""
        result = self._run(ev) if ev.run else None
        if self.kind == "memory":
            fired = self._remember(ev.tick, result)
        else:
            fired = self._fire(ev.tick, result)
        self.fired, self.settled = fired, ev.tick
        return Outcome(ev.tick, fired, self.schema.weight if fired else 0.0, result)

    def _run(self, ev):
        # The protocol hands over the settled tick's own dicts: views, not copies.
        ctx = Context.settled(ev.tick, self.start_tick, ev.level, MappingProxyType(ev.levels), self._weights,
                              self.schema.params, self.robot, self._name, ev.percepts,
                              MappingProxyType(ev.inputs), self._warn)
        try:
            if self.kind == "memory":
                return self.schema.evaluate(ctx, self.state)
            return self.schema.evaluate(ctx)
        except Exception as err:  # noqa: BLE001 - user code must not stop the tick
            self._log(("raised", self._name), f"{self._name}: evaluate() raised {type(err).__name__}: {err} "
                                             f"at {raised_at(err)}; treating as not firing")
            return None

    def _fire(self, tick: int, result) -> bool:
        """A stateless schema: fires iff it returned a JSON-able percept (an actuator: iff a
        competence is in control; a zero command is not firing, but is its percept)."""
        if self.kind == "actuator":
            fired = isinstance(result, dict) and result.get("competence") is not None
            value = result
        else:
            fired = result is not None
            value = result if fired else None
        frozen, self._text, self._plain = None, None, None
        if value is not None:
            try:
                frozen = self._freeze_checked(tick, fired, value)
            except (codec.CodecError, TypeError, ValueError) as err:
                self._unjson(err)
                fired, frozen, self._text = False, None, None
        self.answer = codec.Percept(tick, self._name, fired, frozen, None)
        return fired

    def _freeze_checked(self, tick: int, fired: bool, value):
        """``freeze(value)``, refusing what is not JSON-able or too large (CodecError).
        Plain JSON data well under the size limit is frozen and checked in one walk; its
        JSON is made only if someone asks (service, percept topic, taps)."""
        try:
            frozen, bound = freeze_json(value)
        except NotSure:
            pass
        else:
            if bound + _ENVELOPE + 12 * len(self._name) <= codec.MAX_PERCEPT_CHARS:
                if fired:
                    self._plain = (tick, True, value, None)
                return frozen
        # Encoding checks the percept is JSON-able and not too large.
        self._text = codec.encode_percept(tick, self._name, fired, value)
        return freeze(value)

    def _remember(self, tick: int, result) -> bool:
        """A memory: the new state is what it returned (None keeps the old one, FORGET
        clears it); it fires iff it returned a new state. Its answer holds the state at the
        end of this tick and, for readers it does not precede, the one before."""
        previous = (max(tick - 1, 0), self._state_frozen)      # tick 0: the initial state
        before, before_bound = self.state, self._state_bound
        fired = True
        frozen = None
        self._text = None
        self._plain = None
        try:
            if result is None:
                fired = False
            elif isinstance(result, str) and result == Memory.FORGET:
                self.state, fired, self._state_bound = None, False, None
            else:
                try:
                    # Plain JSON data with string keys: its own copy is exactly
                    # json.loads(json.dumps(result)), made in one walk with its frozen form.
                    self.state, frozen, self._state_bound = _json_copy(result)
                except NotSure:
                    self._state_bound = None
                    self.state = json.loads(json.dumps(result, allow_nan=False))   # own copy, JSON-able
            if self.state is not None:
                bound = self._state_bound
                if (bound is not None and (before is None or before_bound is not None)
                        and bound + (before_bound or 4) + 2 * _ENVELOPE + 12 * len(self._name) <= codec.MAX_PERCEPT_CHARS):
                    # Certainly not too large: its JSON is made only if someone asks.
                    self._plain = (tick, fired, self.state, (previous[0], before))
                else:
                    # Encoding checks the state is not too large (json.loads made it: plain).
                    self._text = codec.encode_percept(tick, self._name, fired, self.state,
                                                      (previous[0], before), plain=True)
        except (codec.CodecError, TypeError, ValueError) as err:
            self._unjson(err)
            fired, self._text, self._plain = False, None, None
        if self.state is not before:
            self._state_frozen = freeze(self.state) if frozen is None else frozen
        self.answer = codec.Percept(tick, self._name, fired,
                                    self._state_frozen if self.state is not None else None, previous)
        return fired

    def _unjson(self, err) -> None:
        self._log(("unjson", self._name), f"{self._name}: percept is not JSON-able ({err}); treating as not firing")
