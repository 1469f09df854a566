"""How a schema node's reports travel: one delivery path behind a small interface.

A schema node settles a tick and says what it reports (activation, percept, suppression,
drive in control) to its :class:`Transport`; the transport carries each report by every
route that has a reader, in this order: the receivers hosted on the same
:class:`LocalBus` (in-process, decoded values, FIFO), DDS (a std_msgs/String of the
report's JSON, when a reader outside may listen: another process, ``ros2 topic echo``) and
the bus's recorder taps (the same JSON, without a DDS write). The JSON is made only if
DDS or a tap takes it. What a node receives comes back through its ``hear_*`` methods
(in-process) or its subscriptions (DDS); nodes on one bus subscribe to each other too (the
ROS graph shows every edge), and recognise their own writes coming back (LocalBus.own).
"""
import traceback
import weakref
from collections import deque

from rclpy.event_handler import PublisherEventCallbacks, UnsupportedEventTypeError
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from . import codec

# What an in-process simulator offers beside its sensor topics: simulated time (see
# LocalBus.set_clock).
CLOCK_TOPIC = "/clock"
# The profile of rclpy's own /clock subscription (TimeSource, made by use_sim_time).
TIME_SOURCE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)


class LocalBus:
    """In-process delivery of activation and suppression between schema nodes of one process.

    Why: in one executor a DDS hop costs ~25 us plus (de)serialisation; a schema graph sends
    ~40 such messages per tick. Nodes hosted on the same bus hand each other the decoded
    values through a FIFO queue instead (drained iteratively: no deep recursion, the same
    order as publishing). The ROS topics are still published whenever anything outside
    subscribes (``ros2 topic echo``, other processes), so what is observable is unchanged.
    ``hosted`` = the (robot, schema) pairs that will be on this bus.

    ``local_inputs``: an in-process simulator will feed the sensors' input topics the same
    way (see :meth:`local_input_topics`), so sensors on this bus
    do not subscribe to them. Whatever it turns out not to deliver is subscribed over DDS
    (:meth:`inputs_settled`). Why: a DDS hop of a sensor message costs ~40 us in-process.
    ``taps``: in-process observers (an embedded recorder), each called as ``tap(topic, text)``
    with the data of every std_msgs/String a node on this bus publishes (activation,
    percept, suppression, drive in control, trial ack) - or would publish if anything
    outside subscribed - so they see every message without a DDS write.
    ``sources``: the in-process input sources (the simulator, see :meth:`add_source`); an
    observer may join their own taps (``source.taps``, ``source.tapped_types()``).

    Commands: a source may take actuator outputs (cmd_vel) in-process too
    (:meth:`take_commands`); an actuator on this bus then hands its message over instead
    of a DDS write, and writes it to DDS as well while anyone else subscribes. Why: the
    DDS hop of cmd_vel (a signed write, a take, a deserialisation and a signature check
    per robot and tick) is the last DDS message of a tick in single hosting.

    The clock: with ``local_inputs``, a source that offers ``/clock`` (CLOCK_TOPIC) sets
    the ROS clocks of the nodes on this bus in-process (:meth:`set_clock`) and each node's
    own ``/clock`` subscription (made by ``use_sim_time``) is removed. Why: one DDS
    delivery per node per tick (23 in a foraging graph) cost 0.8-1.8 ms of process CPU per
    tick (a 120 s foraging trial on a loaded 2-core machine, 2026-12-20), as much as the
    schemas' own work. The nodes keep ``use_sim_time``
    true and read the same simulated time; ``/clock`` is still written to DDS for anyone
    else who subscribes. With no in-process clock source (a child process of per-layer
    hosting) one ``/clock`` subscription sets every node's clock (:meth:`follow_clock`),
    for the same reason: one delivery per process and tick instead of one per node.
    """

    def __init__(self, hosted, local_inputs: bool = False):
        self.hosted = set(hosted)
        self.nodes = {}
        self._queue = deque()
        self._draining = False
        self._act_listeners = {}
        self._sup_listeners = {}
        # Sensor input topics delivered in-process: all of them until a source says which
        # it delivers (None: no in-process source, sensors subscribe over DDS).
        self.local_inputs = bool(local_inputs)
        self.input_topics = None
        self._inputs = {}                  # topic -> [(node, callable(msg))]
        self._clocks = {}                  # (robot, schema) -> the node's ROS clock (set_clock)
        self._commands = {}                # actuator output topic -> (callable(msg), its DDS readers)
        self.taps = []
        self.sources = []
        self._written = {}                 # topic -> {text: None}: our latest DDS writes
        self._clock_sub = None             # follow_clock: the one /clock subscription

    def local(self, robot: str, name: str) -> bool:
        """True if schema ``name`` of ``robot`` is (or will be) on this bus."""
        return (robot, name) in self.hosted

    def register(self, node) -> None:
        """Add a SchemaNode."""
        self.nodes[(node.robot, node.schema.name)] = node
        if self._clock_sub is not None or (self.input_topics is not None and CLOCK_TOPIC in self.input_topics):
            self._take_clock(node)                # a node added later (a revived one)
        self._act_listeners.clear()
        self._sup_listeners.clear()

    def unregister(self, node) -> None:
        """Remove a SchemaNode (on destroy)."""
        self.nodes.pop((node.robot, node.schema.name), None)
        self._clocks.pop((node.robot, node.schema.name), None)
        self.hosted.discard((node.robot, node.schema.name))
        self._act_listeners.clear()
        self._sup_listeners.clear()
        for topic, listeners in self._inputs.items():
            self._inputs[topic] = [(n, fn) for n, fn in listeners if n is not node]

    # ------------------------------------------------------------------ simulator inputs
    def takes_local(self, topic: str) -> bool:
        """Whether a sensor on this bus reads ``topic`` from :meth:`deliver_inputs`."""
        if not self.local_inputs:
            return False
        return self.input_topics is None or topic in self.input_topics

    def local_input_topics(self, offered) -> set:
        """An in-process source (the simulator) delivers ``offered`` topics; returns those
        the sensors on this bus read (and CLOCK_TOPIC, if offered, when nodes are on this
        bus: the source then calls :meth:`set_clock` every tick). Sensor inputs it does not
        offer get DDS subscriptions."""
        if not self.local_inputs:
            return set()
        offered = set(offered) if self.input_topics is None else set(offered) & self.input_topics
        wanted = set()
        for node in self.nodes.values():
            wanted |= set(node.input_topic_names()) & offered
        if CLOCK_TOPIC in offered and self.nodes:
            wanted.add(CLOCK_TOPIC)
        self._settle_inputs(frozenset(wanted))
        return wanted

    def add_source(self, node) -> None:
        """An in-process input source (a node delivering through :meth:`deliver_inputs`)."""
        if not any(n is node for n in self.sources):
            self.sources.append(node)

    def inputs_settled(self) -> None:
        """No (further) in-process source: sensor inputs nobody delivers go back to DDS."""
        if self.local_inputs and self.input_topics is None:
            self._settle_inputs(frozenset())

    def _settle_inputs(self, topics) -> None:
        self.input_topics = topics
        for topic in list(self._inputs):
            if topic not in topics:
                del self._inputs[topic]
        for node in list(self.nodes.values()):
            node.subscribe_missing_inputs()
            if CLOCK_TOPIC in topics:
                self._take_clock(node)

    def _take_clock(self, node) -> None:
        """``node``'s clock is set by :meth:`set_clock` from now on, not by its own
        ``/clock`` subscription (removed; if ``use_sim_time`` is set false, its clock reads
        wall time as usual, and set true again, rclpy subscribes to ``/clock`` anew)."""
        self._clocks[(node.robot, node.schema.name)] = node.get_clock()
        for sub in list(node.subscriptions):
            if sub.topic_name == CLOCK_TOPIC:
                node.destroy_subscription(sub)

    def follow_clock(self, node) -> None:
        """No in-process clock source: ``node`` subscribes ``/clock`` (with the profile of
        rclpy's own clock subscription) for every node on this bus, whose clocks
        :meth:`set_clock` sets on each message instead of their own subscriptions."""
        for other in self.nodes.values():
            self._take_clock(other)
        self._clock_sub = node.create_subscription(Clock, CLOCK_TOPIC, self._on_clock, TIME_SOURCE_QOS)

    def _on_clock(self, msg) -> None:
        self.set_clock(msg.clock)

    def take_commands(self, takers: dict, readers: int = 0) -> None:
        """An in-process source takes actuator outputs: ``{absolute topic: callable(msg)}``;
        ``readers``: its own DDS subscriptions on each of those topics (a DDS write is
        still needed when the topic has more)."""
        for topic, fn in takers.items():
            self._commands[topic] = (fn, int(readers))

    def command_taker(self, topic: str):
        """(callable(msg), its DDS readers) taking actuator output ``topic`` in-process, or None."""
        return self._commands.get(topic)

    def set_clock(self, stamp) -> None:
        """Simulated time ``stamp`` (a builtin_interfaces/Time) on every node's clock: what
        their ``/clock`` subscriptions did (rclpy's TimeSource), once per tick for all."""
        now = Time.from_msg(stamp)
        for clock in self._clocks.values():
            clock.set_ros_time_override(now)

    def listen_input(self, node, topic: str, fn) -> None:
        """``fn(msg)`` is called for every message of ``topic`` the source delivers."""
        self._inputs.setdefault(topic, []).append((node, fn))

    def deliver_inputs(self, messages) -> None:
        """Hand ``[(topic, msg), ...]`` to the listening sensors, in order; each delivery is
        drained before the next one, as when each was its own DDS callback."""
        for topic, msg in messages:
            for _, fn in self._inputs.get(topic, ()):
                self.post(fn, msg)

    def activation_listeners(self, robot: str, name: str) -> tuple:
        """``hear_activation`` of each node on this bus that waits for ``name``'s activation."""
        key = (robot, name)
        if key not in self._act_listeners:
            self._act_listeners[key] = tuple(n.hear_activation for (r, _), n in sorted(self.nodes.items())
                                             if r == robot and (name in n.spec.sources or name in n.spec.waits))
        return self._act_listeners[key]

    def suppression_listeners(self, robot: str, name: str) -> tuple:
        """``hear_suppression`` of each node on this bus that waits for drive ``name``'s report."""
        key = (robot, name)
        if key not in self._sup_listeners:
            self._sup_listeners[key] = tuple(n.hear_suppression for (r, _), n in sorted(self.nodes.items())
                                             if r == robot and name in n.spec.suppressors)
        return self._sup_listeners[key]

    # The nodes on this bus also subscribe to each other's topics over DDS, so that the ROS
    # graph shows every edge and outside messages are heard; a DDS write of ours comes back
    # to them and is recognised by its text (it was delivered in-process already).
    RECENT = 256                       # writes remembered per topic

    def wrote(self, topic: str, text: str) -> None:
        """A node on this bus wrote ``text`` to DDS on ``topic``."""
        recent = self._written.get(topic)
        if recent is None:
            recent = self._written[topic] = {}
        recent[text] = None
        if len(recent) > self.RECENT:
            del recent[next(iter(recent))]

    def own(self, topic: str, text: str) -> bool:
        """Whether ``text`` on ``topic`` is one of our own recent DDS writes coming back."""
        recent = self._written.get(topic)
        return recent is not None and text in recent

    def post(self, fn, *args) -> None:
        """Run ``fn(*args)`` after the deliveries already queued (FIFO)."""
        self._queue.append(((fn,), args))
        if not self._draining:
            self._drain()

    def post_each(self, fns, *args) -> None:
        """:meth:`post` of ``fn(*args)`` for each of ``fns``, in turn (a report's receivers):
        one entry of the queue, so what they post runs after all of them."""
        self._queue.append((fns, args))
        if not self._draining:
            self._drain()

    def _drain(self) -> None:
        self._draining = True
        queue = self._queue
        try:
            while queue:
                fns, args = queue.popleft()
                for fn in fns:
                    try:
                        fn(*args)
                    except Exception:  # noqa: BLE001 - one bad delivery must not stop the others
                        traceback.print_exc()
        finally:
            self._draining = False


class CountedPublisher:
    """A publisher that knows its subscription count without asking DDS on every write.

    Why: a schema node decides three times per tick whether anyone outside listens
    (asking DDS costs ~2 us each). The count follows the publisher's *matched* events,
    which the executor delivers as soon as a subscription comes or goes, and
    :meth:`refresh` re-reads it from DDS (the node does so at each trial start and on its
    timer), so a subscriber that appears later (``ros2 topic echo``, a recorder) gets the
    messages published once it is matched, as before.
    """

    __slots__ = ("pub", "count", "topic", "local", "__weakref__")

    def __init__(self, node: Node, msg_type, topic: str, qos, local: int = 0):
        self.count = 0
        self.local = local                # subscriptions of nodes on our bus (hear us in-process)
        self.topic = topic                # absolute; Publisher.topic_name costs ~1.5 us a call
        ref = weakref.ref(self)

        def on_matched(info, ref=ref):     # weak: the publisher must not keep us alive
            me = ref()
            if me is not None:
                me.count = info.current_count
        try:
            self.pub = node.create_publisher(msg_type, topic, qos,
                                             event_callbacks=PublisherEventCallbacks(matched=on_matched))
        except UnsupportedEventTypeError:   # an RMW without matched events: the timer refresh only
            self.pub = node.create_publisher(msg_type, topic, qos)
        self.refresh()

    def refresh(self) -> int:
        """Re-read the subscription count from DDS; returns it."""
        self.count = self.pub.get_subscription_count()
        return self.count

    def publish(self, msg) -> None:
        """Write ``msg`` (whether or not anyone listens: the caller checks :attr:`count`)."""
        self.pub.publish(msg)


class Outlet:
    """One stream of a schema node (a CountedPublisher) and when it goes over DDS.

    ``always``: write every report (remote receivers expect it: the trial ack waits for
    them, so the count is >= 1 anyway); ``ask``: no local bus, so receivers elsewhere may
    read it at any time: ask DDS for the count at each write; otherwise the count kept by
    matched events decides (only observers can listen).
    """

    __slots__ = ("pub", "always", "ask")

    def __init__(self, pub: CountedPublisher, always: bool = False, ask: bool = False):
        self.pub, self.always, self.ask = pub, always, ask

    def dds(self) -> bool:
        """Whether a DDS write of the next report can reach a reader that did not hear it
        in-process already (a write costs ~50 us)."""
        if self.always:
            return True
        return (self.pub.refresh() if self.ask else self.pub.count) > self.pub.local


class Transport:
    """The delivery path of one schema node ``node`` (its robot and schema ``name``).

    ``outlets``: {"activation", "percept", "suppression", "drive_in_control", "ack"} ->
    Outlet (suppression only for drives, drive in control only for actuators).
    ``bus``: the LocalBus the node is hosted on (None: every report over DDS).
    """

    def __init__(self, robot: str, name: str, outlets: dict, bus=None):
        self.robot, self.name = robot, name
        self.bus = bus
        self._out = outlets

    def _send(self, outlet: Outlet, encode, *args) -> None:
        """Write ``encode(*args)`` to DDS if a reader may listen; show it to the taps either
        way (the text is made only if one of them takes it)."""
        dds = outlet.dds()
        taps = self.bus.taps if self.bus is not None else ()
        if dds or taps:
            text = encode(*args)
            if dds:
                outlet.pub.publish(String(data=text))
                if self.bus is not None:
                    self.bus.wrote(outlet.pub.topic, text)
            for tap in taps:
                tap(outlet.pub.topic, text)

    def activation(self, tick: int, level: float) -> None:
        """Our level for ``tick`` to every receiver (and every schema that waits for us)."""
        bus = self.bus
        if bus is not None:
            hear = bus.activation_listeners(self.robot, self.name)
            if hear:
                bus.post_each(hear, self.name, tick, level)
        self._send(self._out["activation"], codec.encode_activation, tick, self.name, level)

    def suppression(self, tick: int, active: bool, suppresses) -> None:
        """A drive's report for ``tick``: whether it is active, whom it suppresses."""
        bus = self.bus
        if bus is not None:
            hear = bus.suppression_listeners(self.robot, self.name)
            if hear:
                bus.post_each(hear, self.name, tick, active, suppresses)
        self._send(self._out["suppression"], codec.encode_suppression, tick, self.name, active, suppresses)

    def percept(self, text) -> None:
        """A fired percept on the percept topic (``text()`` makes its JSON). In-process
        readers read the answer itself (SchemaNode.answer), so nothing is posted."""
        self._send(self._out["percept"], text)

    def drive_in_control(self, tick: int, drive, competence) -> None:
        """Which drive commanded the wheels at ``tick`` (for observers only)."""
        self._send(self._out["drive_in_control"], codec.encode_drive_in_control, tick, drive, competence)

    def ack(self, text: str) -> None:
        """A trial ack (always written: the simulator waits for it)."""
        self._send(self._out["ack"], str, text)

    def output(self, topic: str, msg, pub, sign=None) -> None:
        """An actuator's output ``msg`` on ``topic`` (absolute; ``pub`` its publisher):
        in-process to the taker on our bus (the simulator) if there is one, and over DDS
        if anyone else may read it; ``sign(topic, msg)`` stamps it as the run's before a
        DDS write."""
        taker = self.bus.command_taker(topic) if self.bus is not None else None
        if taker is None or pub.get_subscription_count() > taker[1]:
            if sign is not None:
                sign(topic, msg)
            pub.publish(msg)
        if taker is not None:
            taker[0](msg)
