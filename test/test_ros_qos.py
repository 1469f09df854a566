"""The graph as a default-QoS ROS user sees it (what `ros2 topic echo/pub` and rclpy do):
from another process, a default subscriber hears fresh clock, percepts and activations
(no replayed history), and a default publisher on a schema topic and on cmd_vel is
matched by the graph's subscribers. QoS profiles: docs/interfaces.md, "QoS"."""
import contextlib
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
# One pytest-xdist worker runs this module (--dist loadgroup): its module fixture is made once.
pytestmark = [pytest.mark.timeout(150), pytest.mark.xdist_group('qos_bringup')]
DEFAULT_QOS = 10          # rclpy's default: reliable, volatile, keep last 10 (as ros2 topic pub/echo)
TICK_S = 0.064


@contextlib.contextmanager
def run_with_user(args, name, domain=None, out=subprocess.DEVNULL):
    """``bringup.py foraging ARGS`` (real time, 600 s) and, in this process, a default-QoS
    user node ``name`` on its domain; yields (process, node, executor); stops both."""
    domain = int(os.environ["ROS_DOMAIN_ID"]) if domain is None else domain
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    proc = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "bringup.py"), "foraging", *args,
                             "--rate", "1.0", "--duration", "600", "--quiet"], env=env, stdout=out,
                            stderr=subprocess.STDOUT if out is not subprocess.DEVNULL else subprocess.DEVNULL,
                            start_new_session=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node(name, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        yield proc, node, ex
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.fixture(scope="module")
def bringup():
    """random_wandering in per-node hosting (every schema edge is a DDS subscription), real time."""
    with run_with_user(["--strategy", "random_wandering", "--hosting", "per-node"], "default_qos_user") as (_, node, ex):
        yield node, ex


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


@pytest.mark.timeout(240)     # start (90 s), discovery (60 s), the refusal (2 x 30 s): hang guards
def test_single_hosting_shows_every_edge_and_refuses_outside_reports(tmp_path):
    """In one process the schema nodes hand each other reports in-process, yet the ROS graph
    (`ros2 topic info`, `ros2 node info`) shows every activation and suppression edge as a
    subscription and every percept edge as a get_percept client; a default-QoS publisher on a
    schema topic is matched, and its report is refused with a log line, not dropped unseen."""
    from experiment_harness import runconfig
    from schema_nodes.tick import ProtocolSpec
    strategy = "approach_general_feeder_position"
    graph = runconfig.build_graphs("foraging", strategy, runconfig.load("foraging"))[0]
    log = tmp_path / "bringup.log"
    with open(log, "w") as out, run_with_user(["--strategy", strategy], "graph_inspector", out=out,
                                              domain=int(os.environ["ROS_DOMAIN_ID"]) + 1) as (proc, node, ex):
        clock = []
        node.create_subscription(Clock, "/clock", lambda m: clock.append(m.clock.sec), DEFAULT_QOS)
        assert spin_until(ex, lambda: clock and clock[-1] >= 2, 90), "the run did not start"
        r = graph.robot

        def missing_edges():
            missing = []
            known = set(node.get_node_names_and_namespaces())
            for name in graph.schemas:
                if (name, "/" + r) not in known:
                    missing.append(f"{name} not discovered")
                    continue
                spec = ProtocolSpec.from_graph(graph, name)
                subs = {topic for topic, _ in node.get_subscriber_names_and_types_by_node(name, "/" + r)}
                for src in {*spec.sources, *spec.waits}:
                    if f"/{r}/{src}/activation" not in subs:
                        missing.append(f"{name} <- {src} activation")
                missing += [f"{name} <- {d} suppression" for d in spec.suppressors
                            if f"/{r}/{d}/suppression" not in subs]
                clients = {srv for srv, _ in node.get_client_names_and_types_by_node(name, "/" + r)}
                missing += [f"{name} <- {p} get_percept" for p in spec.providers
                            if f"/{r}/{p}/get_percept" not in clients]
            return missing
        # Discovery is asynchronous: on a loaded machine this node may learn of the run's
        # endpoints after its clock has started, so wait for them (60 s hang guard).
        spin_until(ex, lambda: not missing_edges(), 60)
        missing = missing_edges()
        assert not missing, missing
        topic = f"/{r}/obstacle_sense/activation"
        pub = node.create_publisher(String, topic, DEFAULT_QOS)
        assert spin_until(ex, lambda: pub.get_subscription_count() >= 1, 30)
        tick = round((clock[-1] + 1) / TICK_S)
        pub.publish(String(data=json.dumps({"tick": tick, "sender": "obstacle_sense", "level": 1.0})))
        assert spin_until(ex, lambda: "refusing a report of obstacle_sense" in log.read_text(), 30), log.read_text()
        assert proc.poll() is None                       # the run goes on
