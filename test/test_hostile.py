"""Hostile input: an outside node publishes garbage on the project's topics while a graph runs
(DDS delivery: Host(local_bus=False), so in-process receivers hear outsiders). Nothing crashes,
no tick is lost (no command timeout) and the trajectory hash equals an undisturbed run's.

Out of scope (documented): a well-formed spoof that names a real sender and the current tick
cannot be told apart from the real message without publisher identity."""
import json
import re
import math

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

pytest.importorskip("rclpy")

from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import TwistStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import Image, Range  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from khepera_sim.node import KheperaSimNode  # noqa: E402
from schema_nodes.hosting import Host  # noqa: E402
from schema_nodes.qos import LOCKSTEP_QOS  # noqa: E402
from experiment_harness import runconfig  # noqa: E402

STRATEGY = "random_wandering"
DURATION = 4.0
SEED = 5
START_AT = 15          # hostile traffic starts once the run is at this trial tick (stale ticks < 5)

CFG = runconfig.load("foraging")
GRAPHS = runconfig.build_graphs("foraging", STRATEGY, CFG)
SCHEMAS = sorted(GRAPHS[0].schemas)

huge = "x" * 40_000
bad_numbers = st.sampled_from([float("nan"), float("inf"), -float("inf"), -1, 1e308, 2 ** 80, "1", None, True])
far_future = st.integers(10 ** 6, 2 ** 60)
stale = st.integers(0, 4)
unknown = st.sampled_from(["intruder", "", "a" * 300, "wheels2", "../x", "khepera9/move_drive"])


def payloads(sender_names):
    known = st.sampled_from(sender_names)
    fields = st.fixed_dictionaries({}, optional={
        "tick": st.one_of(far_future, stale, bad_numbers, st.integers(-10 ** 9, -1)),
        "stamp": st.one_of(bad_numbers, st.floats(allow_nan=True)),
        "sender": st.one_of(unknown, known),
        "level": st.one_of(bad_numbers, st.floats(-1e9, 1e9)),
        "active": st.one_of(st.booleans(), bad_numbers),
        "suppresses": st.one_of(st.lists(st.one_of(unknown, known), max_size=3), bad_numbers),
        "fired": st.one_of(st.booleans(), bad_numbers),
        "percept": st.one_of(st.none(), st.just(huge), st.dictionaries(st.text(max_size=5), bad_numbers, max_size=3)),
        "trial": st.one_of(bad_numbers, st.text(max_size=5)),
        "node": st.one_of(unknown, bad_numbers),
    })

    def dump(d):
        # A plausible tick only together with an unknown sender (else it would be a spoof).
        if isinstance(d.get("tick"), int) and not isinstance(d.get("tick"), bool) and 5 <= d["tick"] < 10 ** 6:
            d["sender"] = "intruder"
        return json.dumps(d, allow_nan=True, default=str)
    return st.one_of(fields.map(dump), st.text(max_size=200), st.just(huge), st.just("[" * 5000),
                     st.just('{"tick": 1e400, "trial": 1e400, "start_tick": -5}'), st.just("null"))


string_topics = ([f"/khepera1/{s}/activation" for s in SCHEMAS] + [f"/khepera1/{s}/percept" for s in SCHEMAS]
                 + ["/khepera1/suppression", "/khepera1/drive_in_control", "/sim/trial", "/sim/trial_ack"])
message = st.one_of(
    st.tuples(st.sampled_from(string_topics), payloads(SCHEMAS)),
    st.tuples(st.just("cmd_vel"), st.tuples(st.sampled_from(["khepera2", "khepera1"]),
                                            st.sampled_from([float("nan"), 0.1, float("inf")]),
                                            st.one_of(st.integers(10 ** 6, 2 ** 31 - 1), st.integers(-2 ** 31, -1)))),
    st.tuples(st.sampled_from(["/khepera1/ir_0", "/khepera1/ir_3", "/khepera1/camera/image_raw"]),
              st.tuples(st.sampled_from([float("nan"), -1.0, float("inf"), 1e30]),
                        st.one_of(st.integers(10 ** 6, 2 ** 31 - 1), st.integers(-2 ** 31, -1)))),
)


def topic_type(topic, payload):
    if topic == "cmd_vel":
        return f"/{payload[0]}/cmd_vel", TwistStamped
    if re.fullmatch(r"/khepera1/ir_\d", topic):
        return topic, Range
    if topic.endswith("image_raw"):
        return topic, Image
    return topic, String


class Hostile(Node):
    def __init__(self, context):
        super().__init__("hostile_outsider", context=context)
        self.pubs = {}

    def pub(self, topic, mtype):
        if topic not in self.pubs:
            self.pubs[topic] = self.create_publisher(mtype, topic, LOCKSTEP_QOS)
        return self.pubs[topic]

    def send(self, topic, payload):
        if topic == "cmd_vel":
            robot, value, sec = payload
            msg = TwistStamped()
            msg.header.stamp = Time(sec=sec, nanosec=0)
            msg.twist.linear.x, msg.twist.angular.z = value, value
            self.pub(f"/{robot}/cmd_vel", TwistStamped).publish(msg)
        elif re.fullmatch(r"/khepera1/ir_\d", topic):
            value, sec = payload
            msg = Range(radiation_type=Range.INFRARED, range=value)
            msg.header.stamp = Time(sec=sec, nanosec=0)
            self.pub(topic, Range).publish(msg)
        elif topic.endswith("image_raw"):
            value, sec = payload
            msg = Image(height=1, width=3, encoding="bgr8" if math.isnan(value) else "rgb8", step=9, data=bytes(5))
            msg.header.stamp = Time(sec=sec, nanosec=0)
            self.pub(topic, Image).publish(msg)
        else:
            self.pub(topic, String).publish(String(data=payload))


def run(messages=()):
    nodes = {}
    files = CFG["files"]

    def sim_factory(context):
        nodes["sim"] = KheperaSimNode(seed=SEED, rate="max", duration=DURATION,
                                      expected_acks=sum(g.schema_count() for g in GRAPHS), robots=1,
                                      world=runconfig.abs_path(files["world"]["path"]),
                                      robot_config=runconfig.abs_path(files["robot"]["path"]), context=context)
        return nodes["sim"]

    def hostile_factory(context):
        nodes["hostile"] = Hostile(context)
        return nodes["hostile"]

    with Host(GRAPHS, mode="single", local_bus=False, extra_nodes=[sim_factory, hostile_factory]) as host:
        sim, hostile = nodes["sim"], nodes["hostile"]
        for topic, payload in messages:        # publishers exist (and match) before the run gets there
            hostile.pub(*topic_type(topic, payload))
        assert host.spin_until(lambda: sim.finished or sim.world.trial_tick >= START_AT, timeout=60)
        for topic, payload in messages:
            hostile.send(topic, payload)
        assert host.spin_until(lambda: sim.finished, timeout=120)
        stats = sim.stats()
    return stats


@pytest.fixture(scope="module")
def baseline():
    return run()


@settings(max_examples=3, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(st.lists(message, min_size=20, max_size=60))
def test_hostile_messages_do_not_change_the_run(baseline, messages):
    stats = run(messages)
    assert stats["command_timeouts"] == 0
    assert stats["trial_time"] == pytest.approx(baseline["trial_time"])
    assert stats["trajectory_sha256"] == baseline["trajectory_sha256"]
