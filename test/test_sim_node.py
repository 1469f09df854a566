"""The /khepera_sim node with real rclpy and EventsExecutor (domain and localhost: conftest)."""
import json
import math
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import BatteryState, Image, Range  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from khepera_sim.node import KheperaSimNode  # noqa: E402
from khepera_sim.qos import LATCHED_QOS, LOCKSTEP_QOS  # noqa: E402

pytestmark = pytest.mark.timeout(60)
TICK_NS = 64_000_000


class Harness:
    """A sim node plus a probe node (publishes commands/acks, records clock/events/energy)."""

    def __init__(self, context, **options):
        # The streams are volatile: tick 0 waits until the probe's /clock reader is matched.
        self.sim = KheperaSimNode(context=context, expected_readers={"/clock": 1}, **options)
        self.probe = rclpy.create_node("probe", context=context)
        self.clock, self.events, self.trials, self.energy = [], [], [], []
        q = LOCKSTEP_QOS
        self.probe.create_subscription(Clock, "/clock", lambda m: self.clock.append(
            m.clock.sec * 1_000_000_000 + m.clock.nanosec), q)
        self.probe.create_subscription(String, "/sim/events", lambda m: self.events.append(json.loads(m.data)), q)
        self.probe.create_subscription(String, "/sim/trial", lambda m: self.trials.append(json.loads(m.data)),
                                       LATCHED_QOS)
        self.probe.create_subscription(BatteryState, "/khepera1/energy", self.energy.append, q)
        self.cmd = {n: self.probe.create_publisher(TwistStamped, f"/{n}/cmd_vel", q) for n in ("khepera1", "khepera2")}
        self.ack = self.probe.create_publisher(String, "/sim/trial_ack", q)
        self.executor = EventsExecutor(context=context)
        self.executor.add_node(self.sim)
        self.executor.add_node(self.probe)

    def spin_until(self, cond, timeout=60.0):
        """Spin until ``cond()``; ``timeout`` is a hang guard only (a loaded machine is slow, not wrong)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return cond()

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def send(self, tick, linear=0.0, angular=0.0, robot="khepera1"):
        msg = TwistStamped()
        ns = tick * TICK_NS
        msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        msg.twist.linear.x, msg.twist.angular.z = float(linear), float(angular)
        self.cmd[robot].publish(msg)

    def saw_tick(self, tick):
        return tick * TICK_NS in self.clock

    def close(self):
        self.executor.shutdown()
        self.sim.destroy_node()
        self.probe.destroy_node()


@pytest.fixture(scope="module")
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.shutdown(context=ctx)


@pytest.fixture
def harness(request, context):
    h = Harness(context, **getattr(request, "param", {}))
    yield h
    h.close()


@pytest.mark.parametrize("harness", [{"robot_overrides": {"command_timeout": 30.0}}], indirect=True)
def test_topics_types_and_lockstep(harness):
    h = harness
    assert h.spin_until(lambda: h.saw_tick(0))
    expected = {
        "/khepera1/camera/image_raw": Image, "/khepera1/pose": PoseStamped, "/khepera1/energy": BatteryState,
        "/khepera1/injury": Vector3Stamped, "/khepera1/cmd_vel": TwistStamped, "/clock": Clock,
        "/sim/events": String, "/sim/trial": String, "/sim/trial_ack": String, "/sim/markers": MarkerArray,
        **{f"/khepera1/ir_{i}": Range for i in range(6)},
    }

    def type_name(cls):
        return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"

    def all_there():
        found = dict(h.probe.get_topic_names_and_types())
        return all(type_name(t) in found.get(n, []) for n, t in expected.items())

    assert h.spin_until(all_there), dict(h.probe.get_topic_names_and_types())
    # Discovery is asynchronous: the service may be learnt of after the topics.
    assert h.spin_until(lambda: "/khepera_sim/reset" in dict(h.probe.get_service_names_and_types()))
    markers = []
    h.probe.create_subscription(MarkerArray, "/sim/markers", markers.append, LATCHED_QOS)   # the scenery
    assert h.spin_until(lambda: markers)
    namespaces = {m.ns for m in markers[0].markers}
    assert {"arena", "landmarks", "feeder", "obstacles", "robots"} <= namespaces
    assert sum(m.ns == "landmarks" for m in markers[0].markers) == 8  # two panels per corner
    # No command yet: the simulator stays at tick 0.
    h.spin_for(0.5)
    assert h.sim.world.tick == 0 and not h.saw_tick(1)
    h.send(5, 0.1)  # a command for another tick is ignored
    h.spin_for(0.3)
    assert h.sim.world.tick == 0
    h.send(0, 0.1)
    assert h.spin_until(lambda: h.saw_tick(1))
    assert h.sim.world.tick == 1 and h.sim.trial_time == pytest.approx(0.064)
    assert h.sim.timeouts == 0


@pytest.mark.parametrize("harness", [{"robot_overrides": {"command_timeout": 30.0}}], indirect=True)
def test_bad_commands_are_warned_and_zero(harness):
    h = harness
    assert h.spin_until(lambda: h.saw_tick(0))
    pose0 = h.sim.world.robot("khepera1").pose
    h.send(0, robot="khepera2")  # robot not in this (one-robot) trial
    assert h.spin_until(lambda: h.sim.bad_commands == 1)
    assert h.spin_until(lambda: any(e["type"] == "bad_command" and e["robot"] == "khepera2" for e in h.events))
    assert h.sim.world.tick == 0
    h.send(0, float("nan"), 1.0)
    assert h.spin_until(lambda: h.saw_tick(1))
    assert h.sim.bad_commands == 2
    assert h.spin_until(lambda: any(e["type"] == "bad_command" and e["robot"] == "khepera1" for e in h.events))
    h.send(1, math.inf, float("-inf"))
    assert h.spin_until(lambda: h.saw_tick(2))
    # Zero commands: only wheel noise times zero -> the robot has not moved.
    assert h.sim.world.robot("khepera1").pose == pytest.approx(pose0, abs=1e-9)
    h.send(2, 0.1)  # still running normally
    assert h.spin_until(lambda: h.saw_tick(3))


@pytest.mark.parametrize("harness", [{"robot_overrides": {"command_timeout": 0.3}}], indirect=True)
def test_command_timeout_advances_with_zero_command(harness):
    h = harness
    assert h.spin_until(lambda: h.saw_tick(0))
    pose0 = h.sim.world.robot("khepera1").pose
    assert h.spin_until(lambda: h.saw_tick(1))
    assert h.sim.timeouts >= 1
    assert h.spin_until(lambda: any(e["type"] == "command_timeout" and e["robot"] == "khepera1" for e in h.events))
    assert h.sim.world.robot("khepera1").pose == pytest.approx(pose0, abs=1e-9)


@pytest.mark.parametrize("harness", [{"robot_overrides": {"command_timeout": 30.0}, "seed": 3}], indirect=True)
def test_reset_service_restarts_trial_with_new_seed(harness):
    h = harness
    world = h.sim.world
    fx, fy = world.feeder.position
    assert h.spin_until(lambda: h.saw_tick(0))
    # Put the robot at the feeder: the first step feeds it and empties the feeder.
    world.set_pose("khepera1", fx + world.robots[0].radius + world.feeder.radius + 0.002, fy, 0.0)
    for k in range(3):
        h.send(k)
        assert h.spin_until(lambda k=k: h.saw_tick(k + 1))
    assert not world.feeder.full and world.robot("khepera1").feedings == 1
    old_tick = world.tick
    h.sim.set_parameters([Parameter("seed", Parameter.Type.INTEGER, 7)])
    client = h.probe.create_client(Trigger, "/khepera_sim/reset")
    assert h.spin_until(client.service_is_ready)
    future = client.call_async(Trigger.Request())
    assert h.spin_until(future.done)
    info = json.loads(future.result().message)
    assert future.result().success and info["seed"] == 7 and info["trial"] == 1
    assert info["start_tick"] == old_tick + 1 > old_tick
    assert h.spin_until(lambda: h.saw_tick(info["start_tick"]))
    assert world.feeder.full and world.robot("khepera1").energy == 1.0 and world.robot("khepera1").feedings == 0
    stamp_ns = info["start_tick"] * TICK_NS
    assert h.spin_until(lambda: any(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == stamp_ns
                                    and m.charge == 1.0 for m in h.energy))
    assert h.spin_until(lambda: h.trials and h.trials[-1]["trial"] == 1)
    # Events travel on their own topic: wait for them rather than assume they beat /clock.
    assert h.spin_until(lambda: [e["type"] for e in h.events].count("trial_start") == 2)
    types = [e["type"] for e in h.events]
    assert "feeding" in types and "trial_end" in types
    # Python API: same seed again gives the same pose trace as the service's trial.
    for k in range(info["start_tick"], info["start_tick"] + 5):
        h.send(k, 0.1, 0.5)
        assert h.spin_until(lambda k=k: h.saw_tick(k + 1))
    digest = h.sim.trajectory_sha256()
    again = h.sim.reset(7)
    assert again["start_tick"] > info["start_tick"] + 5
    for k in range(again["start_tick"], again["start_tick"] + 5):
        assert h.spin_until(lambda k=k: h.saw_tick(k))
        h.send(k, 0.1, 0.5)
    assert h.spin_until(lambda: h.saw_tick(again["start_tick"] + 5))
    assert h.sim.trajectory_sha256() == digest


@pytest.mark.parametrize("harness", [{"expected_acks": 2}], indirect=True)
def test_expected_acks_makes_the_trial_wait(harness):
    h = harness
    assert h.spin_until(lambda: h.trials)
    assert h.trials[0]["trial"] == 0
    h.spin_for(0.5)
    assert not h.clock
    h.ack.publish(String(data=json.dumps({"trial": 0, "node": "a"})))
    h.ack.publish(String(data=json.dumps({"trial": 9, "node": "stale"})))  # other trial: ignored
    h.ack.publish(String(data=json.dumps({"trial": 0, "node": "a"})))      # duplicate: counts once
    h.ack.publish(String(data="not json"))
    h.spin_for(0.5)
    assert not h.clock
    h.ack.publish(String(data=json.dumps({"trial": 0, "node": "b"})))
    assert h.spin_until(lambda: h.saw_tick(0))
    assert h.spin_until(lambda: any(e["type"] == "trial_start" for e in h.events))
    start = next(e for e in h.events if e["type"] == "trial_start")
    assert start["acks"] == ["a", "b"]


@pytest.mark.parametrize("harness", [{"expected_nodes": ["/k/a", "/k/b"],
                                      "robot_overrides": {"start_timeout": 0.5}}], indirect=True)
def test_a_start_that_times_out_names_the_nodes_it_did_not_hear(harness):
    h = harness
    assert h.spin_until(lambda: h.trials)
    h.ack.publish(String(data=json.dumps({"trial": 0, "node": "/k/a"})))
    assert h.spin_until(lambda: h.saw_tick(0))          # after start_timeout, degraded
    assert h.sim.expected_acks == 2
    (entry,) = h.sim.degraded
    assert entry["node"] == "/khepera_sim" and entry["tick"] == 0
    assert "1/2 acks" in entry["reason"] and "no ack from /k/b" in entry["reason"]
    assert "/k/a" not in entry["reason"]


@pytest.mark.parametrize("harness", [{"expected_nodes": ["/k/a", "/k/b", "/k/c", "/k/d"],
                                      "robot_overrides": {"start_timeout": 6.0}}], indirect=True)
def test_start_timeout_counts_from_the_last_ack_so_a_slow_start_is_waited_for(harness):
    """Acks 2.5 s apart: 7.5 s in all, longer than start_timeout, but never 6 s without one."""
    h = harness
    assert h.spin_until(lambda: h.trials)
    for node in ("/k/a", "/k/b", "/k/c"):
        h.ack.publish(String(data=json.dumps({"trial": 0, "node": node})))
        h.spin_for(2.5)
    assert not h.clock                                   # still waiting, not degraded
    h.ack.publish(String(data=json.dumps({"trial": 0, "node": "/k/d"})))
    assert h.spin_until(lambda: h.saw_tick(0))
    assert h.sim.degraded == []


def note(node, ready, waiting="the subscribers of /k/x/activation (1 matched of 2 in the graph)", trial=0):
    """A schema node's progress note: it cannot ack yet; ``ready`` of its start conditions hold."""
    return String(data=json.dumps({"trial": trial, "node": node, "ready": ready, "waiting": waiting}))


@pytest.mark.parametrize("harness", [{"expected_nodes": ["/k/a"], "robot_overrides": {"start_timeout": 6.0}}],
                         indirect=True)
def test_a_node_still_matching_is_waited_for_while_its_notes_show_more_readiness(harness):
    """No ack for 7.5 s, longer than start_timeout, but a note of more readiness every 2.5 s
    (what a node whose discovery a busy machine slows down sends): a note is not an ack,
    and the start waits for the ack without being degraded."""
    h = harness
    assert h.spin_until(lambda: h.trials)
    for ready in (1, 2, 3):
        h.ack.publish(note("/k/a", ready))
        h.spin_for(2.5)
    assert not h.clock and h.sim.degraded == []          # still waiting: a note is no ack
    h.ack.publish(String(data=json.dumps({"trial": 0, "node": "/k/a"})))
    assert h.spin_until(lambda: h.saw_tick(0))
    assert h.sim.degraded == []


@pytest.mark.parametrize("harness", [{"expected_nodes": ["/k/a", "/k/b"], "robot_overrides": {"start_timeout": 1.0}}],
                         indirect=True)
def test_notes_without_more_readiness_do_not_hold_a_start_and_its_timeout_says_what_was_awaited(harness):
    """The same readiness again (or less, or a malformed note) is no progress: a stuck start
    still ends at start_timeout, and its degraded reason says what each node waited for."""
    h = harness
    assert h.spin_until(lambda: h.trials)
    h.ack.publish(note("/k/a", 4, "the percept service of obstacle_sense"))
    h.ack.publish(String(data=json.dumps({"trial": 0, "node": "/k/b"})))
    end = time.monotonic() + 60                           # hang guard: repeated notes must not hold it
    while not h.saw_tick(0) and time.monotonic() < end:
        for ready in (4, 3):
            h.ack.publish(note("/k/a", ready, "something else"))
        h.ack.publish(String(data=json.dumps({"trial": 0, "node": "/k/a", "ready": "5", "waiting": "x"})))
        h.spin_for(0.2)
    assert h.saw_tick(0)
    (entry,) = h.sim.degraded
    assert "1/2 acks" in entry["reason"]
    assert "no ack from /k/a (waiting for the percept service of obstacle_sense)" in entry["reason"]


@pytest.mark.parametrize("harness", [{"duration": 0.64}], indirect=True)
def test_duration_ends_the_trial(harness):
    h = harness
    ended = []
    h.sim.on_trial_end.append(ended.append)
    for k in range(10):
        assert h.spin_until(lambda k=k: h.saw_tick(k))
        h.send(k, 0.1)
    assert h.spin_until(lambda: h.sim.finished)
    assert ended and ended[0]["trial_time"] == pytest.approx(0.64)
    assert h.spin_until(lambda: any(e["type"] == "trial_end" and e["reason"] == "duration" for e in h.events))
    h.spin_for(0.3)
    assert not h.saw_tick(10) and h.sim.world.tick == 10


def test_single_hosting_writes_sensor_topics_to_dds_only_for_subscribers():
    """In one process the sensors get the simulator's messages in-process; `ros2 topic
    echo` (any DDS subscriber) still sees every tick of a sensor topic, with the values
    the robot had, while an unobserved sensor topic is not written at all."""
    from rclpy.node import Node

    from experiment_harness import runconfig
    from experiment_harness.session import Session

    box = {"pose": []}

    def echo(context):
        node = Node("echo", context=context, start_parameter_services=False, enable_rosout=False)
        node.create_subscription(PoseStamped, "/khepera1/pose", box["pose"].append, LOCKSTEP_QOS)
        box["node"] = node
        return node

    cfg = runconfig.load("foraging")
    with Session("foraging", "random_wandering", cfg, duration=3.0, seed=1, record_poses=True,
                 extra_nodes=[echo]) as session:
        sim = session.sim
        written = {}
        for out in sim._all_outputs():       # count what reaches DDS
            write = out.write
            out.write = lambda data, t=out.topic, w=write: (written.__setitem__(t, written.get(t, 0) + 1), w(data))
        summary = session.run_trial(timeout=120)
        session.host.spin_until(lambda: len(box["pose"]) >= len(session.poses), 60.0)  # hang guard
        poses = list(session.poses)
    assert summary["sim_time"] == pytest.approx(3.0, abs=0.07)
    ticks = len(poses)
    # the subscribed topic: every tick, the pose the simulator had at that tick
    assert written["/khepera1/pose"] == ticks == len(box["pose"])
    for msg, (t, _, x, y, yaw) in zip(box["pose"], poses):
        assert (msg.pose.position.x, msg.pose.position.y) == (x, y)
        assert msg.pose.orientation.z == pytest.approx(math.sin(yaw / 2))
    # unobserved sensor topics are not written, nor /clock: the schema nodes' clocks are
    # set in-process and nobody else subscribes to it
    assert "/khepera1/ir_0" not in written and "/khepera1/camera/image_raw" not in written
    assert "/clock" not in written


def test_markers_the_scenery_sometimes_the_robots_and_feeder_always():
    from khepera_sim.markers import build_markers, build_scenery
    from khepera_sim.world import World

    world = World(robots=2)
    stamp = Time(sec=3)
    full = build_markers(world, stamp)
    dynamic = build_markers(world, stamp, static=False)
    assert {m.ns for m in dynamic.markers} == {"feeder", "robots", "robot_heading"}
    assert {"arena", "landmarks", "obstacles"} <= {m.ns for m in full.markers}
    scenery = build_scenery(world, stamp)
    again = build_markers(world, stamp, scenery=scenery)
    assert [(m.ns, m.id) for m in again.markers] == [(m.ns, m.id) for m in full.markers]
    assert again.markers[0] is scenery[0]                       # reused, not made again
    world.robots[1].alive = False                               # a dead robot's markers are deleted
    gone = [m for m in build_markers(world, stamp, static=False).markers if m.id == 1 and m.ns.startswith("robot")]
    assert gone and all(m.action == m.DELETE for m in gone)
