"""SchemaNode: the rclpy wrapper that turns one schema of a graph into node ``/<robot>/<schema>``.

It owns the ROS plumbing only - activation/percept/suppression topics, the percept
service, percept clients, the trial protocol - and dispatches every callback to the
plain-Python :class:`~schema_nodes.tick.TickProtocol`. Callbacks never block: percepts
are fetched with ``call_async`` and a done-callback that continues the tick.
"""
import json
import time
import traceback
import weakref
from collections import deque
from functools import partial
from typing import Optional

from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import Trigger

from . import codec
from .qos import LOCKSTEP_QOS
from .schema import Context, Memory, kind_of
from .tick import Evaluate, Log, ProtocolSpec, Request, TickProtocol


def activation_topic(robot: str, schema: str) -> str:
    """``/<robot>/<schema>/activation``."""
    return f"/{robot}/{schema}/activation"


def percept_topic(robot: str, schema: str) -> str:
    """``/<robot>/<schema>/percept``."""
    return f"/{robot}/{schema}/percept"


def percept_service(robot: str, schema: str) -> str:
    """``/<robot>/<schema>/get_percept``."""
    return f"/{robot}/{schema}/get_percept"


# Schema nodes of this process, for in-process percept reads: (context id, robot, schema) -> node.
_LOCAL = weakref.WeakValueDictionary()


class _Dead:
    """Stands in _LOCAL for a killed node: in-process requesters get "no answer" at once."""


_DEAD = _Dead()


def local_buses(context) -> list:
    """The LocalBuses of this process's schema nodes in rclpy ``context`` (for in-process taps)."""
    buses = {id(n._bus): n._bus for (ctx, _, _), n in list(_LOCAL.items())
             if ctx == id(context) and getattr(n, "_bus", None) is not None}
    return list(buses.values())


class LocalBus:
    """In-process delivery of activation and suppression between schema nodes of one process.

    Why: in one executor a DDS hop costs ~25 us plus (de)serialisation; a schema graph sends
    ~40 such messages per tick. Nodes hosted on the same bus hand each other the decoded
    values through a FIFO queue instead (drained iteratively: no deep recursion, the same
    order as publishing). The ROS topics are still published whenever anything outside
    subscribes (``ros2 topic echo``, other processes), so what is observable is unchanged.
    ``hosted`` = the (robot, schema) pairs that will be on this bus.

    ``taps``: in-process observers (an embedded recorder), each called as ``tap(topic, msg)``
    with every message a node on this bus publishes - or would publish if anything outside
    subscribed - so they see every message without a DDS write.
    """

    def __init__(self, hosted):
        self.hosted = set(hosted)
        self.nodes = {}
        self._queue = deque()
        self._draining = False
        self._act_listeners = {}
        self._sup_listeners = {}
        self.taps = []
        self.topics = {}          # publisher -> topic name (Publisher.topic_name costs ~1.5 us)

    def local(self, robot: str, name: str) -> bool:
        """True if schema ``name`` of ``robot`` is (or will be) on this bus."""
        return (robot, name) in self.hosted

    def register(self, node) -> None:
        """Add a SchemaNode."""
        self.nodes[(node.robot, node.schema.name)] = node
        self._act_listeners.clear()
        self._sup_listeners.clear()

    def unregister(self, node) -> None:
        """Remove a SchemaNode (on destroy)."""
        self.nodes.pop((node.robot, node.schema.name), None)
        self.hosted.discard((node.robot, node.schema.name))
        self._act_listeners.clear()
        self._sup_listeners.clear()

    def activation_listeners(self, robot: str, name: str) -> list:
        """Nodes on this bus that wait for ``name``'s activation."""
        key = (robot, name)
        if key not in self._act_listeners:
            self._act_listeners[key] = [n for (r, _), n in sorted(self.nodes.items())
                                        if r == robot and (name in n.spec.sources or name in n.spec.waits)]
        return self._act_listeners[key]

    def suppression_listeners(self, robot: str, name: str) -> list:
        """Nodes on this bus that wait for drive ``name``'s suppression report."""
        key = (robot, name)
        if key not in self._sup_listeners:
            self._sup_listeners[key] = [n for (r, _), n in sorted(self.nodes.items())
                                        if r == robot and name in n.spec.suppressors]
        return self._sup_listeners[key]

    def post(self, fn, *args) -> None:
        """Run ``fn(*args)`` after the deliveries already queued (FIFO)."""
        self._queue.append((fn, args))
        if self._draining:
            return
        self._draining = True
        try:
            while self._queue:
                fn, args = self._queue.popleft()
                try:
                    fn(*args)
                except Exception:  # noqa: BLE001 - one bad delivery must not stop the others
                    traceback.print_exc()
        finally:
            self._draining = False


class SchemaNode(Node):
    """One schema of ``graph`` as a ROS node (``schema`` is ``graph.schemas[name]``).

    ``silent_timeout``: wall seconds a source may stay silent on a tick others reported
    before it counts as level 0; ``percept_timeout``: wall seconds a percept request may
    take before it counts as "did not fire".
    """

    def __init__(self, graph, name: str, *, context=None, silent_timeout: float = 1.0,
                 percept_timeout: float = 0.5, enable_rosout: bool = False, local_percepts: bool = True,
                 percept_topics: bool = True, local_bus: Optional[LocalBus] = None):
        super().__init__(name, namespace="/" + graph.robot, context=context,
                         start_parameter_services=False, enable_rosout=enable_rosout)
        self.graph = graph
        self.schema = graph.schemas[name]
        self.kind = kind_of(self.schema)
        self.robot = graph.robot
        self._log = codec.LogLimiter(self.get_logger())
        inputs = self.schema.input_topics() if self.kind == "sensor" else {}
        self._bus = local_bus
        # On a local bus percepts are read in-process, so the percept-topic shortcut is moot.
        self.spec = ProtocolSpec.from_graph(graph, name, silent_timeout, percept_timeout, inputs=inputs,
                                            percept_topics=percept_topics and local_bus is None)
        # In-process providers answer by a direct read of the same answer their service
        # would send (the protocol makes it timing-independent); others by ROS.
        self._local_percepts = local_percepts
        self._local_key = (id(self.context), graph.robot, name)
        _LOCAL[self._local_key] = self
        self.protocol = TickProtocol(self.spec)
        self._subs = []
        self._futures = {}
        self._trial = None
        self._ack_pending = None
        self._dead = False
        self._init_state(None)

        # Outputs.
        self._act_pub = self.create_publisher(String, activation_topic(self.robot, name), LOCKSTEP_QOS)
        self._percept_pub = self.create_publisher(String, percept_topic(self.robot, name), LOCKSTEP_QOS)
        self._service = self.create_service(Trigger, percept_service(self.robot, name), self._on_get_percept)
        self._supp_pub = None
        if self.kind == "drive":
            self._supp_pub = self.create_publisher(String, f"/{self.robot}/suppression", LOCKSTEP_QOS)
            self._suppresses = graph.suppresses(name)
        self._out_pubs = {}
        if self.kind == "actuator":
            for topic, mtype in self.schema.outputs().items():
                self._out_pubs[topic] = self.create_publisher(mtype, f"/{self.robot}/{topic}", LOCKSTEP_QOS)
            self._dic_pub = self.create_publisher(String, f"/{self.robot}/drive_in_control", LOCKSTEP_QOS)
            self._reach = {d: graph.suppression_reach(d) for d in graph.names("drive")}
            self._drives_of = {c: sorted(d for d in graph.ancestors(c) if graph.kind(d) == "drive")
                               for c in graph.sources(name)}

        # Inputs (sources on the same local bus deliver directly, not over DDS).
        local = (lambda n: False) if local_bus is None else (lambda n: local_bus.local(self.robot, n))
        for src in list(self.spec.sources) + [w for w in self.spec.waits if w not in self.spec.sources]:
            if local(src):
                continue
            self._subs.append(self.create_subscription(
                String, activation_topic(self.robot, src), partial(self._on_activation, src), LOCKSTEP_QOS))
        if any(not local(d) for d in self.spec.suppressors):
            self._subs.append(self.create_subscription(
                String, f"/{self.robot}/suppression", self._on_suppression, LOCKSTEP_QOS))
        for key, (topic, mtype) in inputs.items():
            self._subs.append(self.create_subscription(
                mtype, f"/{self.robot}/{topic}", partial(self._on_input, key), LOCKSTEP_QOS))
        for prov in self.spec.topic_providers:
            self._subs.append(self.create_subscription(
                String, percept_topic(self.robot, prov), partial(self._on_published, prov), LOCKSTEP_QOS))
        self._percept_clients = {p: self.create_client(Trigger, percept_service(self.robot, p))
                         for p in self.spec.providers}

        # Trial protocol.
        self._ack_pub = self.create_publisher(String, "/sim/trial_ack", LOCKSTEP_QOS)
        self.create_subscription(String, "/sim/trial", self._on_trial, LOCKSTEP_QOS)
        listeners = set(graph.receivers(name)) | {
            a for a in graph.names("actuator") if name in ProtocolSpec.from_graph(graph, a).waits}
        self._listeners = len([n for n in listeners if not local(n)])    # remote subscribers to expect
        if local_bus is not None:
            local_bus.register(self)
        period = max(0.01, min(0.25, min(silent_timeout, percept_timeout) / 4))
        self._timer = self.create_timer(period, self._on_timer)

    # ------------------------------------------------------------------ state
    def _init_state(self, start_tick: Optional[int]) -> None:
        """Reset the percept answer (and memory state) for a new trial."""
        before = -1 if start_tick is None else start_tick - 1
        self._state = None                       # memory only: state at the end of _settled
        self._settled = before
        self._fired = False
        previous = (max(before - 1, 0), None) if self.kind == "memory" else None
        self._answer_obj = codec.Percept(max(before, 0), self.schema.name, False, None, previous)
        self._answer_text = None

    @property
    def _answer(self) -> str:
        """The percept answer as JSON (what get_percept and the percept topic send)."""
        if self._answer_text is None:
            a = self._answer_obj
            self._answer_text = codec.encode_percept(a.tick, a.sender, a.fired, a.percept, a.previous)
        return self._answer_text

    @property
    def trial(self):
        """The current trial id (None before the first /sim/trial)."""
        return self._trial

    # ------------------------------------------------------------------ callbacks (dispatch only)
    def _on_activation(self, source: str, msg: String) -> None:
        try:
            act = codec.decode_activation(msg.data)
        except codec.CodecError as err:
            self._log.warn(("bad", source), f"{self.schema.name}: ignoring malformed message on "
                                            f"{activation_topic(self.robot, source)}: {err}")
            return
        if act.sender != source:
            self._log.warn(("sender", source), f"{self.schema.name}: ignoring activation from '{act.sender}' "
                                               f"on the topic of '{source}'")
            return
        self._run(self.protocol.on_activation(source, act.tick, act.level, time.monotonic()))

    def _on_suppression(self, msg: String) -> None:
        try:
            sup = codec.decode_suppression(msg.data)
        except codec.CodecError as err:
            self._log.warn("bad-suppression", f"{self.schema.name}: ignoring malformed suppression message: {err}")
            return
        self._run(self.protocol.on_suppression(sup.sender, sup.tick, sup.active, sup.suppresses, time.monotonic()))

    def _on_input(self, key: str, msg) -> None:
        try:
            tick = codec.tick_of(msg.header.stamp)
        except (codec.CodecError, AttributeError) as err:
            self._log.warn(("bad-input", key), f"{self.schema.name}: ignoring input {key} with a bad stamp: {err}")
            return
        self._run(self.protocol.on_input(key, tick, msg, time.monotonic()))

    def _on_published(self, provider: str, msg: String) -> None:
        try:
            answer = codec.decode_percept(msg.data)
            if answer.sender != provider:
                raise codec.CodecError(f"message names sender '{answer.sender}'")
        except codec.CodecError as err:
            self._log.warn(("bad-topic", provider), f"{self.schema.name}: ignoring malformed message on "
                                                    f"{percept_topic(self.robot, provider)}: {err}")
            return
        self._run(self.protocol.on_published_percept(provider, answer, time.monotonic()))

    def _on_answer(self, provider: str, tick: int, future) -> None:
        answer = None
        try:
            if future.cancelled() or future.exception() is not None:
                raise codec.CodecError(f"call failed: {future.exception()!r}")
            answer = codec.decode_percept(future.result().message)
            if answer.sender != provider:
                raise codec.CodecError(f"answer names sender '{answer.sender}'")
        except codec.CodecError as err:
            self._log.warn(("bad-percept", provider), f"{self.schema.name}: ignoring percept of {provider}: {err}")
            answer = None
        self._futures.pop((tick, provider), None)
        self._run(self.protocol.on_percept(provider, tick, answer, time.monotonic()))

    def _on_get_percept(self, request, response):
        # Answer from the last settled tick only: deterministic, never waits.
        response.success = self._fired
        response.message = self._answer
        return response

    def _on_trial(self, msg: String) -> None:
        try:
            trial = codec.decode_trial(msg.data)
        except codec.CodecError as err:
            self._log.warn("bad-trial", f"{self.schema.name}: ignoring malformed /sim/trial: {err}")
            return
        if trial["trial"] == self._trial and trial["start_tick"] == self.protocol.start_tick:
            return                                   # the same trial again (transient local)
        self._trial = trial["trial"]
        self.protocol.reset(trial["start_tick"])
        self._init_state(trial["start_tick"])
        for (tick, prov), future in list(self._futures.items()):
            self._percept_clients[prov].remove_pending_request(future)
        self._futures.clear()
        self._ack_pending = trial["trial"]
        self._try_ack()

    def _on_timer(self) -> None:
        if self._ack_pending is not None:
            self._try_ack()
        self._run(self.protocol.poll(time.monotonic()))

    # ------------------------------------------------------------------ trial ack
    def matched(self) -> bool:
        """True once every subscription, percept client and publisher of this node is matched."""
        if any(sub.get_publisher_count() < 1 for sub in self._subs):
            return False
        if not all(client.service_is_ready() for client in self._percept_clients.values()):
            return False
        if self._act_pub.get_subscription_count() < self._listeners:
            return False
        return all(pub.get_subscription_count() >= 1 for pub in self._out_pubs.values())

    def _try_ack(self) -> None:
        if self.matched():
            out = String()
            out.data = codec.encode_trial_ack(self._ack_pending, f"/{self.robot}/{self.schema.name}")
            self._send(self._ack_pub, out)
            self._ack_pending = None

    # ------------------------------------------------------------------ actions
    def kill(self) -> None:
        """Fault injection: stop taking part at once (no reports, no answers); the host
        destroys the node after the current callback. Receivers see a silent source."""
        self._dead = True
        self._timer.cancel()
        if _LOCAL.get(self._local_key) is self:
            _LOCAL[self._local_key] = _DEAD
        if self._bus is not None:
            self._bus.unregister(self)

    def _run(self, actions) -> None:
        if self._dead:
            return
        for action in actions:
            if isinstance(action, Evaluate):
                self._evaluate(action)
            elif isinstance(action, Request):
                self._request(action)
            elif isinstance(action, Log):
                self._log.warn(action.key, action.message)

    def _request(self, action: Request) -> None:
        req = Trigger.Request()
        local = []
        for prov in action.providers:
            node = _LOCAL.get((self._local_key[0], self.robot, prov)) if self._local_percepts else None
            if node is not None:
                local.append((prov, None if node is _DEAD else node._answer_obj))
                continue
            if self.protocol.muted(prov) and any(k[1] == prov for k in self._futures):
                continue                 # known not to answer: one outstanding probe is enough
            future = self._percept_clients[prov].call_async(req)
            self._futures[(action.tick, prov)] = future
            future.add_done_callback(partial(self._on_answer, prov, action.tick))
        for prov, answer in local:
            self._run(self.protocol.on_percept(prov, action.tick, answer, time.monotonic()))

    def _evaluate(self, ev: Evaluate) -> None:
        name = self.schema.name
        for key in [k for k in self._futures if k[0] <= ev.tick]:     # timed-out requests
            if not self.protocol.muted(key[1]):    # a muted provider's probe stays out
                self._percept_clients[key[1]].remove_pending_request(self._futures.pop(key))
        result = None
        if ev.run:
            ctx = Context(tick=ev.tick, start_tick=self.protocol.start_tick or 0, level=ev.level,
                          levels=ev.levels, weights=self.spec.sources, params=self.schema.params,
                          robot=self.robot, name=name, percepts=ev.percepts, inputs=ev.inputs,
                          warn=partial(self._log.warn, ("schema", name)))
            try:
                if self.kind == "memory":
                    result = self.schema.evaluate(ctx, self._state)
                else:
                    result = self.schema.evaluate(ctx)
            except Exception as err:  # noqa: BLE001 - user code must not stop the tick
                self._log.warn(("raised", name), f"{name}: evaluate() raised {type(err).__name__}: {err}; "
                                                 "treating as not firing")
                result = None
        fired = result is not None
        if self.kind == "actuator":
            # An actuator "fires" when a competence is in control (a zero command is not firing).
            fired = isinstance(result, dict) and result.get("competence") is not None
        previous = (max(ev.tick - 1, 0), self._state) if self.kind == "memory" else None  # tick 0: initial
        text = None
        try:
            if self.kind == "memory":
                if result is None:
                    fired = False
                elif isinstance(result, str) and result == Memory.FORGET:
                    self._state, fired = None, False
                else:
                    self._state = json.loads(json.dumps(result, allow_nan=False))   # own copy, JSON-able
                value = self._state
            else:
                value = result if fired or self.kind == "actuator" else None
            if value is not None:
                # Encoding now also checks the percept is JSON-able and not too large.
                text = codec.encode_percept(ev.tick, name, fired, value, previous)
        except (codec.CodecError, TypeError, ValueError) as err:
            self._log.warn(("unjson", name), f"{name}: percept is not JSON-able ({err}); treating as not firing")
            fired, value, text = False, (self._state if self.kind == "memory" else None), None
        # The answer is kept decoded; its JSON is made on demand (service, percept topic).
        self._answer_obj = codec.Percept(ev.tick, name, fired, value, previous)
        self._answer_text = text
        self._fired, self._settled = fired, ev.tick
        bus = self._bus
        taps = bus.taps if bus is not None else ()
        # Published when fired; skipped when nobody listens (a DDS write costs ~50 us).
        if fired:
            dds = self._percept_pub.get_subscription_count() > 0
            if dds or taps:
                self._send(self._percept_pub, String(data=self._answer), dds)
        if self._supp_pub is not None:
            if bus is not None:
                for node in bus.suppression_listeners(self.robot, name):
                    bus.post(node._local_suppression, name, ev.tick, fired, self._suppresses)
            dds = bus is None or self._supp_pub.get_subscription_count() > 0
            if dds or taps:
                self._send(self._supp_pub, String(data=codec.encode_suppression(ev.tick, name, fired, self._suppresses)),
                           dds)
        if self.kind == "actuator":
            self._actuate(ev, result)
        level = self.schema.weight if fired else 0.0
        if bus is not None:
            for node in bus.activation_listeners(self.robot, name):
                bus.post(node._local_activation, name, ev.tick, level)
        # Published for remote receivers and observers; a DDS write nobody reads is skipped.
        dds = bus is None or self._act_pub.get_subscription_count() > 0
        if dds or taps:
            self._send(self._act_pub, String(data=codec.encode_activation(ev.tick, name, level)), dds)

    def _send(self, pub, msg, dds: bool = True) -> None:
        """Publish ``msg`` on ``pub`` if ``dds``; show it to the bus's taps either way."""
        if dds:
            pub.publish(msg)
        if self._bus is not None and self._bus.taps:
            topic = self._bus.topics.get(pub) or self._bus.topics.setdefault(pub, pub.topic_name)
            for tap in self._bus.taps:
                tap(topic, msg)

    def _local_activation(self, source: str, tick: int, level: float) -> None:
        self._run(self.protocol.on_activation(source, tick, level, time.monotonic()))

    def _local_suppression(self, sender: str, tick: int, active: bool, suppresses) -> None:
        self._run(self.protocol.on_suppression(sender, tick, active, suppresses, time.monotonic()))

    def destroy_node(self):
        """Unregister from in-process percept reads, then destroy."""
        if _LOCAL.get(self._local_key) is self:
            del _LOCAL[self._local_key]
        if self._bus is not None:
            self._bus.unregister(self)
        return super().destroy_node()

    def _actuate(self, ev: Evaluate, command) -> None:
        competence = command.get("competence") if isinstance(command, dict) else None
        drive = None
        if competence is not None:
            active = [d for d in self._drives_of.get(competence, ()) if ev.reports.get(d, (False,))[0]]
            # The drive in control is the active one no other active candidate suppresses.
            for d in active:
                if not any(d in self._reach[o] for o in active if o != d):
                    drive = d
                    break
        for topic, msg in self.schema.messages(command, ev.tick).items():
            self._send(self._out_pubs[topic], msg)
        self._send(self._dic_pub, String(data=codec.encode_drive_in_control(ev.tick, drive, competence)))
