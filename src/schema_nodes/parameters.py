"""A schema node's parameters as ROS parameters (``ros2 param list/get/describe/set``).

Names: ``params.<key>`` for each of the schema's parameters (``Schema.defaults`` merged
with the graph's values), settable; ``schema.class``, ``schema.kind``, ``schema.threshold``,
``schema.weight``, ``silent_timeout`` and ``percept_timeout``, read-only (they are the
graph's structure or the host's timing, fixed when the node is made). A value that is
not a ROS scalar or a non-empty list of one scalar type (a dict, ``None``, a nested or
empty list) is a string parameter holding JSON (its descriptor says so).

Setting ``params.<key>`` is checked at once (the ROS type, then the schema's own
constructor with the new value, and a sensor's or actuator's topics must stay the same:
they are subscribed and advertised at start-up) and either refused with the reason or
accepted; an accepted value takes effect at the next trial (the node's next ``/sim/trial``),
so a running trial keeps the parameters it started with.
"""
from __future__ import annotations

import json
from typing import Optional

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult

from .schema import Schema, thaw

PREFIX = "params."
_SCALARS = (bool, int, float, str)


def ros_value(value):
    """``(value as a ROS parameter value, is_json)`` for a JSON-able schema parameter."""
    if type(value) in _SCALARS:
        return value, False
    if isinstance(value, list) and value:
        kinds = {type(v) for v in value}
        if len(kinds) == 1 and kinds <= set(_SCALARS):
            return list(value), False
    return json.dumps(value, sort_keys=True), True


class SchemaParameters:
    """Declares ``node``'s parameters (see the module) and keeps accepted changes until
    :meth:`take_pending` hands the rebuilt schema over at the next trial."""

    def __init__(self, node, schema: Schema, *, silent_timeout: float, percept_timeout: float):
        self._node = node
        self._schema = schema
        self._json = set()              # keys held as JSON strings
        self._pending: dict = {}        # key -> new value (python), accepted, not yet in force
        self.applied: list = []         # the names take_pending last put in force
        fixed = "fixed when the node is made"
        cls = type(schema)
        self._declare_fixed("schema.class", f"{cls.__module__}.{cls.__qualname__}", "the schema's class; " + fixed)
        self._declare_fixed("schema.kind", schema.kind, "sensor, sense, memory, drive, competence or actuator")
        self._declare_fixed("schema.threshold", float(schema.threshold),
                            "activation needed to evaluate; part of the strategy tree, " + fixed)
        self._declare_fixed("schema.weight", float(schema.weight), "level sent when firing; " + fixed)
        self._declare_fixed("silent_timeout", float(silent_timeout), "wall s a silent source is waited for; " + fixed)
        self._declare_fixed("percept_timeout", float(percept_timeout), "wall s a percept request may take; " + fixed)
        for key, value in sorted(thaw(schema.params).items()):
            ros, is_json = ros_value(value)
            if is_json:
                self._json.add(key)
            node.declare_parameter(PREFIX + key, ros, ParameterDescriptor(
                description=f"parameter of {cls.__name__} {schema.name!r}; a change takes effect at the next trial",
                additional_constraints="a JSON text" if is_json else ""))
        node.add_on_set_parameters_callback(self._on_set)

    def _declare_fixed(self, name: str, value, description: str) -> None:
        self._node.declare_parameter(name, value, ParameterDescriptor(description=description, read_only=True))

    # ------------------------------------------------------------------ changes
    def _on_set(self, parameters) -> SetParametersResult:
        changes = {}
        for param in parameters:
            if not param.name.startswith(PREFIX):
                continue                   # use_sim_time and friends: rclpy's own rules
            key = param.name[len(PREFIX):]
            if key in self._json:
                try:
                    changes[key] = json.loads(param.value)
                except (TypeError, ValueError) as err:
                    return SetParametersResult(successful=False, reason=f"{param.name}: not JSON ({err})")
            else:
                changes[key] = list(param.value) if isinstance(param.value, (list, tuple)) else param.value
        if not changes:
            return SetParametersResult(successful=True)
        reason = self._refusal(changes)
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
        self._pending.update(changes)
        names = ", ".join(PREFIX + k for k in sorted(changes))
        return SetParametersResult(successful=True, reason=f"{names}: takes effect at the next trial")

    def _candidate(self, changes: dict) -> Schema:
        params = thaw(self._schema.params)
        params.update(self._pending)
        params.update(changes)
        s = self._schema
        return type(s)(s.name, threshold=s.threshold, weight=s.weight, params=params)

    def _refusal(self, changes: dict) -> Optional[str]:
        try:
            candidate = self._candidate(changes)
        except Exception as err:  # noqa: BLE001 - the schema's own check, whatever it raises
            return f"refused by {type(self._schema).__name__}: {type(err).__name__}: {err}"
        for what in ("input_topics", "outputs"):
            before, after = getattr(self._schema, what, None), getattr(candidate, what, None)
            if callable(before) and _topics(before()) != _topics(after()):
                return f"refused: changes the schema's topics ({what}), which are made at start-up"
        return None

    def take_pending(self) -> Optional[Schema]:
        """The schema with the accepted changes (None if there are none); call at a trial start."""
        if not self._pending:
            return None
        self._schema = self._candidate({})
        self.applied = sorted(PREFIX + k for k in self._pending)
        self._pending = {}
        return self._schema


def _topics(spec: dict) -> dict:
    return {k: (v[0] if isinstance(v, tuple) else v) for k, v in spec.items()}
