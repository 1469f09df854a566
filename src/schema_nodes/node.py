"""SchemaNode: the rclpy wrapper that turns one schema of a graph into node ``/<robot>/<schema>``.

The paper's semantics, in three parts: the :class:`~schema_nodes.tick.TickProtocol`
collects a tick's activation, suppression, percepts and inputs and says when it is
settled; :class:`~schema_nodes.settle.SchemaCore` fires (or not) and keeps the percept;
the :class:`~schema_nodes.transport.Transport` carries the reports (in-process, DDS,
recorder taps). The node owns the ROS plumbing only - topics, the percept service and
clients, the trial protocol - and dispatches every callback. Callbacks never block:
percepts are fetched with ``call_async`` and a done-callback that continues the tick.
"""
import json
import time
import weakref
from functools import partial
from typing import List, Optional, Tuple

from rclpy.clock import Clock, ClockType, JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from . import codec
from .qos import LATCHED_QOS, STREAM_QOS
from .parameters import SchemaParameters
from .runtoken import RunToken, TrialGate
from .schema import freeze
from .settle import SchemaCore, raised_at  # noqa: F401 - raised_at: part of this module's API
from .departures import DepartureWatch
from .requests import PerceptRequests
from .tick import NOT_LOCAL, Degraded, Evaluate, Log, ProtocolSpec, Request, TickProtocol
from .transport import CountedPublisher, LocalBus, Outlet, Transport

LOCKSTEP_QOS = STREAM_QOS       # every per-tick stream, published and subscribed

# Latched: the schemas killed in the current trial, {"trial", "dead": [{"robot", "schema",
# "tick"}]} (experiment_harness.faults); each node counts them as gone from that tick.
DEAD_TOPIC = "/sim/dead"
# A schema node's last-resort timeout changed a trial: {"trial", "node", "tick", "reason"}.
DEGRADED_TOPIC = "/sim/degraded"
# [wall s] a trial ack still waiting for its matches this long is logged, with the reason.
SLOW_ACK = 20.0


def activation_topic(robot: str, schema: str) -> str:
    """``/<robot>/<schema>/activation``."""
    return f"/{robot}/{schema}/activation"


def suppression_topic(robot: str, drive: str) -> str:
    """``/<robot>/<drive>/suppression``: one drive's suppression reports."""
    return f"/{robot}/{drive}/suppression"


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
_TRIGGER = Trigger.Request()       # a get_percept request (empty; serialised at each call)


def local_buses(context) -> list:
    """The LocalBuses of this process's schema nodes in rclpy ``context`` (for in-process taps)."""
    buses = {id(n._bus): n._bus for (ctx, _, _), n in list(_LOCAL.items())
             if ctx == id(context) and getattr(n, "_bus", None) is not None}
    return list(buses.values())


# The node name the ROS graph gives an endpoint whose node it does not know (yet): the
# participant's node-to-endpoint map (ros_discovery_info) lags DDS discovery, sometimes for
# minutes under load, while the endpoint itself is already matched.
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def covers(subscribers, needed) -> bool:
    """Whether graph subscriptions named ``subscribers`` ("/ns/name") can include one of each
    node in ``needed``: a needed node not seen by name must be one of the unnamed ones."""
    unnamed = sum(1 for s in subscribers if s.rsplit("/", 1)[-1] == UNKNOWN_NODE)
    unseen = len(set(needed) - set(subscribers))
    return len(subscribers) >= len(needed) and unseen <= unnamed


def _can_match(offered, requested) -> bool:
    """Whether a writer with QoS ``offered`` can match a reader with ``requested`` (the two
    policies our writers set; rclpy's qos_check_compatible also flags the graph's
    "infinite" deadline against a writer's unset one)."""
    if requested.reliability == ReliabilityPolicy.RELIABLE and offered.reliability == ReliabilityPolicy.BEST_EFFORT:
        return False
    return not (requested.durability == DurabilityPolicy.TRANSIENT_LOCAL
                and offered.durability == DurabilityPolicy.VOLATILE)


def _frozen(answer: codec.Percept) -> codec.Percept:
    """A decoded percept answer with its values frozen (what in-process answers hold)."""
    previous = None if answer.previous is None else (answer.previous[0], freeze(answer.previous[1]))
    return answer._replace(percept=freeze(answer.percept), previous=previous)


def graph_specs(graph, percept_topics: bool = True) -> dict:
    """{schema: ProtocolSpec.from_graph(graph, schema)} for every schema of ``graph`` (default
    timeouts, no inputs): what a SchemaNode reads of the other schemas' specs. A Host makes
    it once per graph (``specs=``) rather than every node once per schema."""
    return {n: ProtocolSpec.from_graph(graph, n, percept_topics=percept_topics) for n in graph.schemas}


class SchemaNode(Node):
    """One schema of ``graph`` as a ROS node (``schema`` is ``graph.schemas[name]``).

    Sources are waited for until they report, are announced dead (DEAD_TOPIC) or, hosted
    elsewhere, their node leaves the ROS graph (departures.DepartureWatch). Last
    resort for a live but stuck source: ``silent_timeout`` wall seconds a source may stay
    silent on a tick others reported before it counts as level 0; ``percept_timeout``:
    wall seconds a percept request may take before it counts as "did not fire". Either
    reports the trial as degraded (DEGRADED_TOPIC).
    """

    def __init__(self, graph, name: str, *, context=None, silent_timeout: float = 30.0,
                 percept_timeout: float = 20.0, enable_rosout: bool = True, local_percepts: bool = True,
                 percept_topics: bool = True, local_bus: Optional[LocalBus] = None,
                 run_token: Optional[RunToken] = None, specs: Optional[dict] = None):
        # Parameter services on (ros2 param), simulated time (the simulator's /clock), logs to /rosout.
        super().__init__(name, namespace="/" + graph.robot, context=context, enable_rosout=enable_rosout,
                         parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        self.graph = graph
        self.robot = graph.robot
        self._log = codec.LogLimiter(self.get_logger())
        # What the schema does with a settled tick (fire, percept, memory state).
        self.core = SchemaCore(graph.schemas[name], self.robot, graph.sources(name),
                               partial(self._log.warn, ("schema", name)), self._log.warn)
        self.kind = self.core.kind
        self.schema.warm_up()           # before any ack: the first tick costs what any tick does
        self._params = SchemaParameters(self, self.schema, silent_timeout=silent_timeout,
                                        percept_timeout=percept_timeout)
        inputs = self.schema.input_topics() if self.kind == "sensor" else {}
        self._bus = local_bus
        local = (lambda n: False) if local_bus is None else (lambda n: local_bus.local(self.robot, n))
        # Providers on our bus are read in-process; the percept-topic shortcut is for the others
        # (the provider counts exactly these readers before it acks a trial).
        spec = ProtocolSpec.from_graph(graph, name, silent_timeout, percept_timeout, inputs=inputs,
                                       percept_topics=percept_topics)
        self.spec = spec._replace(topic_providers=tuple(p for p in spec.topic_providers if not local(p)))
        # In-process providers answer by a direct read of the same answer their service
        # would send (the protocol makes it timing-independent); others by ROS.
        self._local_key = (id(self.context), graph.robot, name)
        _LOCAL[self._local_key] = self
        self.protocol = TickProtocol(self.spec)
        if local_percepts:
            # (context, robot, provider) -> its node, looked up per read: a provider may be
            # killed (_DEAD) or come later; one not in this process is asked by ROS.
            keys = {p: (self._local_key[0], graph.robot, p) for p in self.spec.providers}
            get = _LOCAL.get

            def local_answer(prov, keys=keys, get=get):
                node = get(keys[prov])
                if node is None:
                    return NOT_LOCAL
                return None if node is _DEAD else node.core.answer
            self.protocol.local_answer = local_answer
        self._subs = []
        self._requests = PerceptRequests()    # get_percept calls in flight
        self._trial = None
        self._ack_pending = None
        self._ack_since = None          # wall time the pending ack began to wait
        self._ack_ready = -1
        self._gate = TrialGate(run_token)    # only the run's own trials reset this node
        self._sign = run_token.sign_command if run_token is not None else None
        self._dead = False
        self._clock_jumps = None        # follows /clock once a source is gone (_on_gone)
        self.degraded_reports = 0       # DEGRADED_TOPIC messages this node has written
        self.dds_heard = 0              # messages and calls taken from DDS (bench.py stack --hosting)

        # Outputs. ``local``: the subscriptions of nodes on our bus, which hear us in-process.
        # The other schemas' specs (every node of a run reads percept topics alike).
        specs = graph_specs(graph, percept_topics) if specs is None else specs
        others = {n: sp for n, sp in specs.items() if n != name}
        self._local_sources = {n for n in (*self.spec.sources, *self.spec.waits, *self.spec.suppressors) if local(n)}
        local_readers = sum(1 for n, sp in others.items() if local(n) and (name in sp.sources or name in sp.waits))
        self._act_pub = CountedPublisher(self, String, activation_topic(self.robot, name), LOCKSTEP_QOS,
                                         local=local_readers)
        self._percept_pub = CountedPublisher(self, String, percept_topic(self.robot, name), LOCKSTEP_QOS)
        self._service = self.create_service(Trigger, percept_service(self.robot, name), self._on_get_percept)
        self._supp_pub = None
        if self.kind == "drive":
            supp_readers = sum(1 for n, sp in others.items() if local(n) and name in sp.suppressors)
            self._supp_pub = CountedPublisher(self, String, suppression_topic(self.robot, name), LOCKSTEP_QOS,
                                              local=supp_readers)
            self._suppresses = graph.suppresses(name)
        self._out_pubs = {}
        self._dic_pub = None
        if self.kind == "actuator":
            for topic, mtype in self.schema.outputs().items():
                self._out_pubs[topic] = self.create_publisher(mtype, f"/{self.robot}/{topic}", LOCKSTEP_QOS)
            self._dic_pub = CountedPublisher(self, String, f"/{self.robot}/drive_in_control", LOCKSTEP_QOS)
            self._reach = {d: graph.suppression_reach(d) for d in graph.names("drive")}
            self._drives_of = {c: sorted(d for d in graph.ancestors(c) if graph.kind(d) == "drive")
                               for c in graph.sources(name)}

        # Inputs. Sources on our bus deliver in-process; we subscribe to their topics as well,
        # so that the ROS graph shows the edge and a message from outside is heard (refused).
        for src in list(self.spec.sources) + [w for w in self.spec.waits if w not in self.spec.sources]:
            self._subs.append(self.create_subscription(
                String, activation_topic(self.robot, src), partial(self._on_activation, src), LOCKSTEP_QOS))
        for drive in self.spec.suppressors:
            self._subs.append(self.create_subscription(
                String, suppression_topic(self.robot, drive), partial(self._on_suppression, drive), LOCKSTEP_QOS))
        self._input_subs = {}
        for key, (topic, mtype) in inputs.items():
            if local_bus is not None and local_bus.takes_local(f"/{self.robot}/{topic}"):
                local_bus.listen_input(self, f"/{self.robot}/{topic}", partial(self._on_input, key))
            else:
                self._subscribe_input(key, topic, mtype)
        for prov in self.spec.topic_providers:
            self._subs.append(self.create_subscription(
                String, percept_topic(self.robot, prov), partial(self._on_published, prov), LOCKSTEP_QOS))
        self._percept_clients = {p: self.create_client(Trigger, percept_service(self.robot, p))
                         for p in self.spec.providers}

        # Trial protocol.
        self._ack_pub = CountedPublisher(self, String, "/sim/trial_ack", LOCKSTEP_QOS)
        self.create_subscription(String, "/sim/trial", self._on_trial, LATCHED_QOS)
        self.create_subscription(String, DEAD_TOPIC, self._on_dead, LATCHED_QOS)
        self._degraded_pub = self.create_publisher(String, DEGRADED_TOPIC, LOCKSTEP_QOS)
        self._readers = self._lockstep_readers(others, local)
        self._listeners = len(self._readers[self._act_pub])    # remote subscribers to expect
        # Whether a schema in another process waits for this drive's suppression reports:
        # then they are always written (as when the subscription count was asked each tick).
        self._supp_remote = self.kind == "drive" and any(
            not local(n) and name in sp.suppressors for n, sp in others.items())
        self._transport = self._make_transport()
        # Remote schemas we wait for: gone once their node has left the ROS graph.
        spec = self.spec
        self._departures = DepartureWatch({f"/{self.robot}/{n}": n for n in {
            *spec.sources, *spec.waits, *spec.suppressors, *spec.providers} if not local(n)})
        if local_bus is not None:
            local_bus.register(self)
        period = max(0.01, min(0.25, min(silent_timeout, percept_timeout) / 4))
        # Wall time: the timer must fire while simulated time stands still (a silent source).
        self._timer = self.create_timer(period, self._on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _make_transport(self) -> Transport:
        """Our streams and when each goes over DDS (see transport.Outlet): on a local bus only
        what remote receivers need always; elsewhere every report (the percept topic when a
        reader is there, as DDS says at each write)."""
        bus = self._bus
        outlets = {"activation": Outlet(self._act_pub, always=bus is None or self._listeners > 0),
                   "percept": Outlet(self._percept_pub, ask=bus is None),
                   "ack": Outlet(self._ack_pub, always=True)}
        if self._supp_pub is not None:
            outlets["suppression"] = Outlet(self._supp_pub, always=bus is None or self._supp_remote)
        if self._dic_pub is not None:
            outlets["drive_in_control"] = Outlet(self._dic_pub, always=bus is None)
        return Transport(self.robot, self.schema.name, outlets, bus)

    @property
    def schema(self):
        """The schema this node runs (replaced at a trial start when parameters were set)."""
        return self.core.schema

    @schema.setter
    def schema(self, schema) -> None:
        self.core.schema = schema

    def _lockstep_readers(self, others: dict, local) -> dict:
        """{publisher: names of the remote nodes that need its messages}: a trial is acked
        only once each writer has matched them (the streams are volatile: a reader the writer
        has not matched yet would miss a message, and no history replays it). ``others``:
        the other schemas' ProtocolSpecs."""
        name = self.schema.name
        specs = {n: sp for n, sp in others.items() if not local(n)}
        node_name = f"/{self.robot}/{{}}".format
        readers = {self._act_pub: {node_name(n) for n, sp in specs.items() if name in sp.sources or name in sp.waits},
                   self._percept_pub: {node_name(n) for n, sp in specs.items() if name in sp.topic_providers}}
        if self._supp_pub is not None:
            readers[self._supp_pub] = {node_name(n) for n, sp in specs.items() if name in sp.suppressors}
        return readers

    # ------------------------------------------------------------------ simulator inputs
    def input_topic_names(self) -> list:
        """Absolute topic names of this sensor's inputs (empty for other kinds)."""
        if self.kind != "sensor":
            return []
        return [f"/{self.robot}/{topic}" for topic, _ in self.schema.input_topics().values()]

    def _subscribe_input(self, key: str, topic: str, mtype) -> None:
        sub = self.create_subscription(mtype, f"/{self.robot}/{topic}", partial(self._on_dds_input, key),
                                       LOCKSTEP_QOS)
        self._input_subs[key] = sub
        self._subs.append(sub)

    def subscribe_missing_inputs(self) -> None:
        """Subscribe over DDS to the inputs our bus turned out not to deliver in-process."""
        if self.kind != "sensor" or self._bus is None:
            return
        for key, (topic, mtype) in self.schema.input_topics().items():
            if key not in self._input_subs and not self._bus.takes_local(f"/{self.robot}/{topic}"):
                self._subscribe_input(key, topic, mtype)

    @property
    def trial(self):
        """The current trial id (None before the first /sim/trial)."""
        return self._trial

    # ------------------------------------------------------------------ callbacks (dispatch only)
    def _on_activation(self, source: str, msg: String) -> None:
        self.dds_heard += 1
        topic = activation_topic(self.robot, source)
        if source in self._local_sources and self._bus.own(topic, msg.data):
            return                                   # our bus's own write: heard in-process
        try:
            act = codec.decode_activation(msg.data)
        except codec.CodecError as err:
            self._log.warn(("bad", source), f"{self.schema.name}: ignoring malformed message on {topic}: {err}")
            return
        if act.sender != source:
            self._log.warn(("sender", source), f"{self.schema.name}: ignoring activation from '{act.sender}' "
                                               f"on the topic of '{source}'")
            return
        if source in self._local_sources:
            self._refuse_outside(topic, source, act.tick)
            return
        self._run(self.protocol.on_activation(source, act.tick, act.level, time.monotonic()))

    def _on_suppression(self, drive: str, msg: String) -> None:
        self.dds_heard += 1
        topic = suppression_topic(self.robot, drive)
        if drive in self._local_sources and self._bus.own(topic, msg.data):
            return                                   # our bus's own write: heard in-process
        try:
            sup = codec.decode_suppression(msg.data)
        except codec.CodecError as err:
            self._log.warn(("bad-suppression", drive), f"{self.schema.name}: ignoring malformed suppression "
                                                       f"message on {topic}: {err}")
            return
        if sup.sender != drive:
            self._log.warn(("supp-sender", drive), f"{self.schema.name}: ignoring a suppression report from "
                                                   f"'{sup.sender}' on the topic of '{drive}'")
            return
        if drive in self._local_sources:
            self._refuse_outside(topic, drive, sup.tick)
            return
        self._run(self.protocol.on_suppression(drive, sup.tick, sup.active, sup.suppresses, time.monotonic()))

    def _refuse_outside(self, topic: str, source: str, tick: int) -> None:
        """A well-formed report of ``source`` from outside this process, although ``source``
        is hosted here (its reports come in-process): refused, and said why."""
        self._log.warn(("outside", topic, source), f"{self.schema.name}: refusing a report of {source} for tick "
                                                   f"{tick} on {topic} from outside this process "
                                                   f"({self.protocol.refusal(source, tick)})")

    def _on_input(self, key: str, msg) -> None:
        try:
            tick = codec.tick_of(msg.header.stamp)
        except (codec.CodecError, AttributeError) as err:
            self._log.warn(("bad-input", key), f"{self.schema.name}: ignoring input {key} with a bad stamp: {err}")
            return
        actions = self.protocol.on_input(key, tick, msg, time.monotonic())
        if actions:                      # a sensor's inputs but its last only fill the tick
            self._run(actions)

    def _on_dds_input(self, key: str, msg) -> None:
        self.dds_heard += 1
        self._on_input(key, msg)

    def _on_published(self, provider: str, msg: String) -> None:
        self.dds_heard += 1
        try:
            answer = codec.decode_percept(msg.data)
            if answer.sender != provider:
                raise codec.CodecError(f"message names sender '{answer.sender}'")
        except codec.CodecError as err:
            self._log.warn(("bad-topic", provider), f"{self.schema.name}: ignoring malformed message on "
                                                    f"{percept_topic(self.robot, provider)}: {err}")
            return
        self._run(self.protocol.on_published_percept(provider, _frozen(answer), time.monotonic()))

    def _on_answer(self, provider: str, tick: int, future) -> None:
        self.dds_heard += 1
        answer = None
        try:
            if future.cancelled() or future.exception() is not None:
                raise codec.CodecError(f"call failed: {future.exception()!r}")
            answer = codec.decode_percept(future.result().message)
            if answer.sender != provider:
                raise codec.CodecError(f"answer names sender '{answer.sender}'")
            answer = _frozen(answer)
        except codec.CodecError as err:
            self._log.warn(("bad-percept", provider), f"{self.schema.name}: ignoring percept of {provider}: {err}")
            answer = None
        self._requests.answered((tick, provider))
        self._run(self.protocol.on_percept(provider, tick, answer, time.monotonic()))

    def _on_get_percept(self, request, response):
        # Answer from the last settled tick only: deterministic, never waits.
        self.dds_heard += 1
        response.success = self.core.fired
        response.message = self.core.answer_text()
        return response

    def _on_trial(self, msg: String) -> None:
        try:
            trial = codec.decode_trial(msg.data)
        except codec.CodecError as err:
            self._log.warn("bad-trial", f"{self.schema.name}: ignoring malformed /sim/trial: {err}")
            return
        if trial["trial"] == self._trial and trial["start_tick"] == self.protocol.start_tick:
            return                                   # the same trial again (transient local)
        refused = self._gate.refuse(trial)
        if refused is not None:
            self._log.warn("foreign-trial", f"{self.schema.name}: refused /sim/trial {trial['trial']!r} "
                                            f"(start tick {trial['start_tick']}): {refused}")
            return
        self._gate.accepted(trial)
        changed = self._params.take_pending()       # parameters set during the last trial
        if changed is not None:
            self.schema = changed
            self.get_logger().info(f"{', '.join(self._params.applied)} in force from trial {trial['trial']!r}")
        self._trial = trial["trial"]
        self._refresh_counts()
        self.protocol.reset(trial["start_tick"])
        self.core.reset(trial["start_tick"])
        for (tick, prov), future in self._requests.withdraw():
            self._percept_clients[prov].remove_pending_request(future)
        self._ack_pending = trial["trial"]
        self._ack_since = None                       # a slow ack is timed per trial
        self._ack_ready = -1                         # readiness last told (a progress note)
        self._try_ack()

    def _on_dead(self, msg: String) -> None:
        try:
            dead = json.loads(msg.data)
            entries = [(str(d["robot"]), str(d["schema"]), int(d["tick"])) for d in dead["dead"]]
            trial = dead["trial"]
        except (ValueError, KeyError, TypeError, OverflowError, RecursionError) as err:
            self._log.warn("bad-dead", f"{self.schema.name}: ignoring malformed {DEAD_TOPIC}: {err!r}")
            return
        if trial != self._trial:
            return                       # another trial's deaths (each trial starts healthy)
        for robot, schema, tick in entries:
            if robot == self.robot and schema != self.schema.name:
                self._on_gone(self.protocol.gone(schema, tick, time.monotonic()))

    def _refresh_counts(self) -> None:
        for pub in (self._act_pub, self._percept_pub, self._supp_pub, self._dic_pub):
            if pub is not None:
                pub.refresh()

    def _on_timer(self) -> None:
        self._refresh_counts()   # a safety net: matched events keep the counts up to date
        if self._ack_pending is not None:
            self._try_ack()
        now = time.monotonic()
        if self._requests:
            self._resend(now)
        if self._departures:
            self._watch_departures(now)
        self._run(self.protocol.poll(now))

    def _on_gone(self, actions) -> None:
        """Carry out what a source's loss settled; from then on also follow the simulated
        clock (a tick whose every source is gone gets no report that would open it)."""
        self._run(actions)
        if self.protocol.has_gone and self._clock_jumps is None:
            self._clock_jumps = self.get_clock().create_jump_callback(
                JumpThreshold(min_forward=Duration(nanoseconds=1), min_backward=None, on_clock_change=False),
                post_callback=self._on_clock)
            self._on_clock(None)

    def _on_clock(self, jump) -> None:
        tick = self._clock_tick()
        if tick is not None:
            self._run(self.protocol.started(tick, time.monotonic()))

    def _clock_tick(self) -> Optional[int]:
        """The tick the simulated clock is at (None for a hostile /clock: nothing started)."""
        try:
            return codec.tick_of(self.get_clock().now().nanoseconds)
        except codec.CodecError:
            return None

    def _graph_nodes(self) -> List[str]:
        return [f"{ns.rstrip('/')}/{n}" for n, ns in self.get_node_names_and_namespaces()]

    def _watch_departures(self, now: float) -> None:
        """A due tick stands still: a remote source whose node left the ROS graph is gone
        (TickProtocol.left; the tick is reported degraded), instead of waiting for the
        silent timeout."""
        clock_tick = self._clock_tick()
        if self._trial is None or clock_tick is None:
            return
        if self._departures.due(self.protocol.last_done, clock_tick, now):
            for schema in self._departures.look(self._graph_nodes()):
                self._on_gone(self.protocol.left(schema, now))

    # ------------------------------------------------------------------ trial ack
    def matched(self) -> bool:
        """True once every subscription, percept client and publisher of this node is matched:
        each writer has matched every remote node that needs it and every subscriber the
        graph shows (an observer there at the start sees the whole trial); cmd_vel and the
        acks at least one (the simulator)."""
        return self.unmatched() is None

    def unmatched(self) -> Optional[str]:
        """What :meth:`matched` still waits for, in words (None: nothing)."""
        return self.start_state()[1]

    def start_state(self) -> Tuple[int, Optional[str]]:
        """(ready, waiting): how much of what :meth:`matched` needs holds already - a count
        that only grows while discovery goes on (matched publishers and services, watched
        nodes in the graph, each writer's matched and named subscriptions) - and the first
        thing it still waits for, in words (None: nothing; the node can ack)."""
        ready, waiting = 0, []
        for sub in self._subs:
            if sub.get_publisher_count() >= 1:
                ready += 1
            else:
                waiting.append(f"a publisher on {sub.topic_name}")
        for prov, client in self._percept_clients.items():
            if client.service_is_ready():
                ready += 1
            else:
                waiting.append(f"the percept service of {prov}")
        if self._departures:
            # By name too: a source that leaves the graph later is known to have been there.
            present = set(self._graph_nodes())
            missing = sorted(n for n in self._departures.watched if n not in present)
            ready += len(self._departures.watched) - len(missing)
            if missing:
                waiting.append(f"{', '.join(missing)} in the ROS graph")
        writers = [(p.pub, p.topic, self._readers.get(p, ()), 0)
                   for p in (self._act_pub, self._percept_pub, self._supp_pub, self._dic_pub) if p is not None]
        writers += [(p, p.topic_name, (), 1) for p in self._out_pubs.values()]
        writers.append((self._ack_pub.pub, self._ack_pub.topic, (), 1))
        for pub, topic, needed, at_least in writers:
            names = self._subscribers(pub, topic)
            count = pub.get_subscription_count()
            ready += min(count, len(names)) + len(set(needed) & set(names))
            why = self._writer_unmatched(pub, topic, needed, at_least, names, count)
            if why is None:
                ready += 1
            else:
                waiting.append(f"the subscribers of {topic} ({why})")
        return ready, (waiting[0] if waiting else None)

    def _subscribers(self, pub, topic: str) -> List[str]:
        """Node names ("/ns/name") of the QoS-compatible subscriptions the graph shows on ``topic``."""
        return [f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in self.get_subscriptions_info_by_topic(topic)
                if _can_match(pub.qos_profile, i.qos_profile)]

    def _writer_unmatched(self, pub, topic: str, needed, at_least: int, names, count: int) -> Optional[str]:
        """None if ``pub`` has matched every QoS-compatible subscription the graph shows on
        ``topic`` (``names``; ``count`` matched, at least ``at_least``) and those include one
        of each node in ``needed``; else what the graph shows, in words."""
        if len(names) >= at_least and covers(names, needed) and count >= len(names):
            return None
        missing = sorted(set(needed) - set(names))
        return (f"{count} matched of {len(names)} in the graph: {', '.join(sorted(names))}"
                + (f"; not in the graph by name: {', '.join(missing)}" if missing else ""))

    def _try_ack(self) -> None:
        ready, waiting = self.start_state()
        me = f"/{self.robot}/{self.schema.name}"
        if waiting is None:
            # start_state() found every watched node in the graph: missed later, it is gone.
            self._departures.saw(self._departures.watched)
            self._transport.ack(self._gate.ack(self._ack_pending, me))
            self._ack_pending = None
            self._ack_since = None
            return
        if ready > self._ack_ready:
            # The simulator's start_timeout counts from the last progress it sees: a node
            # whose matching a busy machine slows down tells it that it is getting closer.
            self._ack_ready = ready
            self._transport.ack(self._gate.progress(self._ack_pending, me, ready, waiting))
        now = time.monotonic()
        if self._ack_since is None:
            self._ack_since = now
        elif now - self._ack_since > SLOW_ACK:      # tells a user why a start hangs; changes nothing
            self._log.warn("slow-ack", f"{self.schema.name}: trial {self._ack_pending!r} not acked after "
                                       f"{now - self._ack_since:.0f} s: waiting for {waiting}")

    # ------------------------------------------------------------------ actions
    def kill(self) -> None:
        """Fault injection: stop taking part at once (no reports, no answers); the host
        destroys the node later (Host.kill). Receivers see a silent source."""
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
            kind = type(action)
            if kind is Evaluate:
                self._evaluate(action)
            elif kind is Request:
                self._request(action)
            elif kind is Log:
                self._log.warn(action.key, action.message)
            elif kind is Degraded:
                self.degraded_reports += 1
                self._degraded_pub.publish(String(data=json.dumps(
                    {"trial": self._trial, "node": f"/{self.robot}/{self.schema.name}", "tick": action.tick,
                     "reason": action.reason})))

    def _request(self, action: Request) -> None:
        """get_percept calls to providers in other processes (the protocol reads the
        in-process ones itself: TickProtocol.local_answer)."""
        for prov in action.providers:
            if self.protocol.muted(prov) and any(k[1] == prov for k in self._requests):
                continue                 # known not to answer: one outstanding probe is enough
            self._requests.sent((action.tick, prov), self._call(prov, action.tick), time.monotonic())

    def _call(self, provider: str, tick: int):
        future = self._percept_clients[provider].call_async(_TRIGGER)
        future.add_done_callback(partial(self._on_answer, provider, tick))
        return future

    def _resend(self, now: float) -> None:
        """Send again each percept request unanswered past its time (requests.py says why
        that cannot change what the tick settles to)."""
        for (tick, prov), future in self._requests.due(now):
            self._percept_clients[prov].remove_pending_request(future)
            self._requests.resent((tick, prov), self._call(prov, tick), now)

    def _evaluate(self, ev: Evaluate) -> None:
        """Tick ``ev.tick`` is settled: fire or not, then report it - the percept (if fired),
        a drive's suppression, an actuator's command, and last our activation level."""
        if self._requests:
            self._forget_requests(ev.tick)
        out = self.core.settle(ev)
        if out.fired:
            self._transport.percept(self.core.answer_text)
        if self.kind == "drive":
            self._transport.suppression(ev.tick, out.fired, self._suppresses)
        if self.kind == "actuator":
            self._actuate(ev, out.result)
        self._transport.activation(ev.tick, out.level)

    def _forget_requests(self, tick: int) -> None:
        """Drop percept requests of ticks up to ``tick`` (timed out: the tick settled without
        them); a muted provider's probe stays out."""
        for (_, prov), future in self._requests.withdraw(keep=lambda k: k[0] > tick or self.protocol.muted(k[1])):
            self._percept_clients[prov].remove_pending_request(future)

    def hear_activation(self, source: str, tick: int, level: float) -> None:
        """An activation report delivered in-process (LocalBus)."""
        actions = self.protocol.on_activation(source, tick, level, time.monotonic())
        if actions:                      # most reports only fill a tick still waiting for others
            self._run(actions)

    def hear_suppression(self, sender: str, tick: int, active: bool, suppresses) -> None:
        """A drive's suppression report delivered in-process (LocalBus)."""
        actions = self.protocol.on_suppression(sender, tick, active, suppresses, time.monotonic())
        if actions:
            self._run(actions)

    def destroy_node(self):
        """Unregister from in-process percept reads, then destroy."""
        if _LOCAL.get(self._local_key) is self:
            del _LOCAL[self._local_key]
        if self._bus is not None:
            self._bus.unregister(self)
        if self._clock_jumps is not None:
            self._clock_jumps.unregister()
            self._clock_jumps = None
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
            # In-process to the simulator if it is on our bus, else (and for observers) over
            # DDS, signed: the simulator takes only the run's commands. Checked: the schema made it.
            self._transport.output(f"/{self.robot}/{topic}", msg, self._out_pubs[topic], self._sign)
        # Observers only (ros2 topic echo, the bringup status line, a recorder).
        self._transport.drive_in_control(ev.tick, drive, competence)
