"""The graph as a default-QoS ROS user sees it (what `ros2 topic echo/pub` and rclpy do):
from another process, a default subscriber hears fresh clock, percepts and activations
(no replayed history), and a default publisher on a schema topic and on cmd_vel is
matched by the graph's subscribers. QoS profiles: docs/interfaces.md, "QoS"."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import TwistStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import String  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.timeout(150)
DEFAULT_QOS = 10          # rclpy's default: reliable, volatile, keep last 10 (as ros2 topic pub/echo)
TICK_S = 0.064


@pytest.fixture(scope="module")
def bringup():
    """random_wandering in per-node hosting (every schema edge is a DDS subscription), real time."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "bringup.py"), "foraging",
                             "--strategy", "random_wandering", "--hosting", "per-node", "--rate", "1.0",
                             "--duration", "600", "--quiet"], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("default_qos_user", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        yield node, ex
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def spin_until(ex, cond, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond():
        ex.spin_once(timeout_sec=0.05)
    return cond()


def test_a_default_subscriber_hears_fresh_clock_percepts_and_activations(bringup):
    node, ex = bringup
    clock = []
    node.create_subscription(Clock, "/clock", lambda m: clock.append(m.clock.sec + m.clock.nanosec * 1e-9),
                             DEFAULT_QOS)
    assert spin_until(ex, lambda: clock and clock[-1] >= 3.0, 90), "no /clock (or the run did not start)"
    # Subscribe late: the first message must be of the present tick, not history.
    now = clock[-1]
    percepts, levels = [], []
    node.create_subscription(String, "/khepera1/ir_sensor/percept", lambda m: percepts.append(json.loads(m.data)),
                             DEFAULT_QOS)
    node.create_subscription(String, "/khepera1/move_drive/activation", lambda m: levels.append(json.loads(m.data)),
                             DEFAULT_QOS)
    assert spin_until(ex, lambda: len(percepts) >= 3 and len(levels) >= 3, 30)
    for first in (percepts[0], levels[0]):
        assert first["tick"] * TICK_S >= now - 2 * TICK_S, (first, now)      # fresh, not replayed
    assert [p["tick"] for p in percepts[:3]] == list(range(percepts[0]["tick"], percepts[0]["tick"] + 3))


@pytest.mark.parametrize("topic, mtype", [("/khepera1/obstacle_sense/activation", String),
                                          ("/khepera1/cmd_vel", TwistStamped)])
def test_a_default_publisher_is_matched_by_the_graph(bringup, topic, mtype):
    node, ex = bringup
    pub = node.create_publisher(mtype, topic, DEFAULT_QOS)
    try:
        assert node.count_subscribers(topic) >= 1 or spin_until(ex, lambda: node.count_subscribers(topic) >= 1, 60)
        assert spin_until(ex, lambda: pub.get_subscription_count() >= 1, 30), \
            f"{topic}: {node.count_subscribers(topic)} subscriber(s) in the graph, none matched a default publisher"
    finally:
        node.destroy_publisher(pub)
