"""The schema node's delivery path (schema_nodes.transport) without DDS: reports reach the
in-process receivers first, DDS only when a reader may listen, the taps with the same JSON;
the JSON is made only when someone takes it. An actuator's command goes in-process to a
taker on the bus (the simulator), over DDS (signed) only for other readers; an in-process
clock source replaces the nodes' own /clock subscriptions."""
import json
from types import SimpleNamespace

from builtin_interfaces.msg import Time

from schema_nodes.transport import CLOCK_TOPIC, LocalBus, Outlet, Transport


class FakePub:
    """Stands for a CountedPublisher: a subscription count, and what was written."""

    def __init__(self, topic, count=0, dds_count=None, local=0):
        self.topic, self.count, self.local = topic, count, local
        self._dds_count = count if dds_count is None else dds_count
        self.written, self.refreshed = [], 0

    def refresh(self):
        self.refreshed += 1
        self.count = self._dds_count
        return self.count

    def publish(self, msg):
        self.written.append(msg.data)


def _receiver(bus, robot, name, sources=(), suppressors=()):
    heard = []
    node = SimpleNamespace(robot=robot, schema=SimpleNamespace(name=name),
                           spec=SimpleNamespace(sources={s: 1.0 for s in sources}, waits=(), suppressors=suppressors),
                           hear_activation=lambda *a: heard.append(("activation",) + a),
                           hear_suppression=lambda *a: heard.append(("suppression",) + a))
    bus.register(node)
    return heard


def _transport(bus, **counts):
    pubs = {k: FakePub(f"/r/{k}", counts.get(k, 0)) for k in ("activation", "percept", "suppression", "ack")}
    outlets = {k: Outlet(p) for k, p in pubs.items()}
    outlets["ack"] = Outlet(pubs["ack"], always=True)
    return Transport("r", "drive_a", outlets, bus), pubs


def test_reports_reach_in_process_receivers_and_taps_but_not_dds_without_readers():
    bus = LocalBus({("r", "drive_a"), ("r", "drive_b"), ("r", "go")})
    go = _receiver(bus, "r", "go", sources=("drive_a",))
    drive_b = _receiver(bus, "r", "drive_b", suppressors=("drive_a",))
    tapped = []
    bus.taps.append(lambda topic, text: tapped.append((topic, json.loads(text))))
    transport, pubs = _transport(bus)
    transport.suppression(7, True, ("drive_b",))
    transport.activation(7, 1.0)
    assert drive_b == [("suppression", "drive_a", 7, True, ("drive_b",))]
    assert go == [("activation", "drive_a", 7, 1.0)]
    assert [t for t, _ in tapped] == ["/r/suppression", "/r/activation"]
    assert tapped[1][1] == {"tick": 7, "stamp": 0.448, "sender": "drive_a", "level": 1.0}
    assert all(not p.written for p in pubs.values())


def test_the_receivers_of_one_report_hear_it_in_turn_before_what_they_post_and_a_failing_one_stops_none():
    bus = LocalBus(set())
    order = []

    def receiver(name, then=None, fail=False):
        def hear(tick):
            order.append((name, tick))
            if then is not None:
                bus.post(order.append, (then, tick))      # what a receiver sends on
            if fail:
                raise RuntimeError("a schema node's bug")
        return hear
    first = (receiver("a", then="a's report"), receiver("b", fail=True), receiver("c", then="c's report"))
    bus.post(lambda: (bus.post_each(first, 1), bus.post(order.append, ("queued before", 1))))
    assert order == [("a", 1), ("b", 1), ("c", 1), ("queued before", 1), ("a's report", 1), ("c's report", 1)]
    # the same order as one post per receiver
    order.clear()
    bus.post(lambda: ([bus.post(fn, 2) for fn in first], bus.post(order.append, ("queued before", 2))))
    assert order == [("a", 2), ("b", 2), ("c", 2), ("queued before", 2), ("a's report", 2), ("c's report", 2)]


def test_dds_is_written_when_a_reader_listens_or_always():
    bus = LocalBus({("r", "drive_a")})
    transport, pubs = _transport(bus, activation=1)
    transport.activation(3, 0.0)
    transport.ack('{"trial": 1}')
    assert [json.loads(t)["level"] for t in pubs["activation"].written] == [0.0]
    assert pubs["ack"].written == ['{"trial": 1}']


def test_the_json_is_made_only_when_dds_or_a_tap_takes_it():
    made = []

    def text():
        made.append(1)
        return '{"fired": true}'
    bus = LocalBus({("r", "drive_a")})
    transport, pubs = _transport(bus)
    transport.percept(text)
    assert made == [] and pubs["percept"].written == []
    bus.taps.append(lambda topic, t: None)
    transport.percept(text)
    assert made == [1] and pubs["percept"].written == []


def test_without_a_bus_the_percept_topic_asks_dds_at_each_write():
    pub = FakePub("/r/percept", count=0, dds_count=1)   # a reader DDS knows, matched events not yet
    transport = Transport("r", "sense", {"percept": Outlet(pub, ask=True)}, None)
    transport.percept(lambda: "{}")
    assert pub.refreshed == 1 and pub.written == ["{}"]


class CountingPub:
    """Stands for an rclpy publisher: DDS's subscription count, and what was written."""

    def __init__(self, subscribers):
        self.subscribers, self.written = subscribers, []

    def get_subscription_count(self):
        return self.subscribers

    def publish(self, msg):
        self.written.append(msg)


def test_an_actuator_output_goes_in_process_and_over_dds_only_for_other_readers():
    bus = LocalBus({("r", "wheels")})
    taken, signed = [], []
    bus.take_commands({"/r/cmd_vel": taken.append}, readers=1)      # the simulator's own DDS reader
    transport = Transport("r", "wheels", {}, bus)
    pub = CountingPub(1)
    transport.output("/r/cmd_vel", "k1", pub, sign=lambda topic, msg: signed.append((topic, msg)))
    assert taken == ["k1"] and pub.written == [] and signed == []
    pub.subscribers = 2                                               # an observer (ros2 topic echo, a recorder)
    transport.output("/r/cmd_vel", "k2", pub, sign=lambda topic, msg: signed.append((topic, msg)))
    assert taken == ["k1", "k2"] and pub.written == ["k2"] and signed == [("/r/cmd_vel", "k2")]
    other = CountingPub(0)                                            # a topic nobody takes in-process
    transport.output("/r/other", "x", other, sign=lambda topic, msg: signed.append((topic, msg)))
    assert other.written == ["x"] and taken == ["k1", "k2"]
    alone = CountingPub(1)                                            # no bus: DDS, signed
    Transport("r", "wheels", {}, None).output("/r/cmd_vel", "k3", alone, sign=lambda t, m: signed.append((t, m)))
    assert alone.written == ["k3"] and signed[-1] == ("/r/cmd_vel", "k3")


class _Clock:
    def __init__(self):
        self.set = []

    def set_ros_time_override(self, time):
        self.set.append(time.nanoseconds)


def _clocked_node(bus, name):
    subs = [SimpleNamespace(topic_name=CLOCK_TOPIC), SimpleNamespace(topic_name="/r/other")]
    node = SimpleNamespace(robot="r", schema=SimpleNamespace(name=name), clock=_Clock(), subs=subs,
                           input_topic_names=lambda: ["/r/ir_0"], subscribe_missing_inputs=lambda: None)
    node.get_clock = lambda: node.clock
    node.subscriptions = subs
    node.destroy_subscription = subs.remove
    bus.register(node)
    return node


def test_an_in_process_clock_source_sets_every_nodes_clock_instead_of_their_subscriptions():
    bus = LocalBus({("r", "a"), ("r", "b")}, local_inputs=True)
    a = _clocked_node(bus, "a")
    assert [s.topic_name for s in a.subs] == [CLOCK_TOPIC, "/r/other"]     # until a source says it delivers /clock
    assert bus.local_input_topics({"/r/ir_0", "/r/pose", CLOCK_TOPIC}) == {"/r/ir_0", CLOCK_TOPIC}
    b = _clocked_node(bus, "b")                                              # a node added later (revived)
    assert [s.topic_name for s in a.subs] == [s.topic_name for s in b.subs] == ["/r/other"]
    bus.set_clock(Time(sec=2, nanosec=48_000_000))
    assert a.clock.set == b.clock.set == [2_048_000_000]
    bus.unregister(b)
    bus.set_clock(Time(sec=2, nanosec=112_000_000))
    assert a.clock.set == [2_048_000_000, 2_112_000_000] and b.clock.set == [2_048_000_000]


def test_without_an_in_process_clock_the_nodes_keep_their_clock_subscriptions():
    bus = LocalBus({("r", "a")}, local_inputs=True)
    a = _clocked_node(bus, "a")
    assert bus.local_input_topics({"/r/ir_0"}) == {"/r/ir_0"}
    bus.inputs_settled()
    assert [s.topic_name for s in a.subs] == [CLOCK_TOPIC, "/r/other"]


def test_without_a_clock_source_one_clock_subscription_sets_every_nodes_clock():
    """A child process of per-layer hosting: one /clock subscription (on the first node, with
    rclpy's own profile) for every node on the bus, instead of one per node."""
    from rosgraph_msgs.msg import Clock
    from schema_nodes.transport import TIME_SOURCE_QOS
    bus = LocalBus({("r", "a"), ("r", "b"), ("r", "c")})
    a, b = _clocked_node(bus, "a"), _clocked_node(bus, "b")
    made = []

    def create_subscription(mtype, topic, callback, qos):
        made.append((mtype, topic, qos))
        a.subs.append(SimpleNamespace(topic_name=topic, callback=callback))
        return a.subs[-1]
    a.create_subscription = create_subscription
    bus.follow_clock(a)
    assert made == [(Clock, CLOCK_TOPIC, TIME_SOURCE_QOS)]
    c = _clocked_node(bus, "c")                                              # a node added later
    assert [s.topic_name for s in b.subs] == [s.topic_name for s in c.subs] == ["/r/other"]
    assert [s.topic_name for s in a.subs] == ["/r/other", CLOCK_TOPIC]      # the process's one
    a.subs[-1].callback(Clock(clock=Time(sec=3, nanosec=200_000_000)))
    assert a.clock.set == b.clock.set == c.clock.set == [3_200_000_000]


def test_in_process_subscribers_do_not_count_as_readers_and_own_writes_are_recognised():
    """The nodes of a bus subscribe to each other over DDS too (an honest ROS graph): those
    subscriptions hear every report in-process already, so only a reader beyond them makes
    a DDS write, and that write, coming back to them, is known as the bus's own."""
    bus = LocalBus({("r", "drive_a"), ("r", "go")})
    _receiver(bus, "r", "go", sources=("drive_a",))
    pub = FakePub("/r/activation", count=1, local=1)           # matched: only go's subscription
    transport = Transport("r", "drive_a", {"activation": Outlet(pub)}, bus)
    transport.activation(3, 1.0)
    assert pub.written == []
    pub.count = 2                                              # ros2 topic echo joins
    transport.activation(4, 0.5)
    assert len(pub.written) == 1 and bus.own("/r/activation", pub.written[0])
    assert not bus.own("/r/activation", pub.written[0].replace("0.5", "0.25"))   # an outsider's text
    assert not bus.own("/r/other", pub.written[0])
    for k in range(2 * LocalBus.RECENT):                       # remembered: the latest writes only
        bus.wrote("/r/activation", f"text {k}")
    assert not bus.own("/r/activation", pub.written[0]) and bus.own("/r/activation", f"text {2 * LocalBus.RECENT - 1}")
