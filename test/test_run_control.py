"""Control belongs to the run that started it (issue 15, item 6; docs/interfaces.md "Run token").

A run (`scripts/bringup.py` in a child process) is attacked from this test process, an
ordinary rclpy node with default QoS, in the three ways tried in the issue: a well-formed
`/sim/trial` 50 ticks ahead, a call of `/khepera_sim/reset`, and `cmd_vel` stamped with the
current tick. Each is refused, logged, counted in the summary's `interference`, and the
trajectory equals an undisturbed run's with the same seed. With `--teleop` a teleoperator's
`cmd_vel_teleop` does drive the robot, and the summary says so.
"""
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

import rclpy  # noqa: E402
from geometry_msgs.msg import Twist, TwistStamped, Vector3  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from schema_nodes.runtoken import RunToken, TrialGate, base_frame  # noqa: E402

# One pytest-xdist worker runs this module (--dist loadgroup): its module fixture is made once.
pytestmark = pytest.mark.xdist_group('run_control_baseline')

ROOT = Path(__file__).resolve().parents[1]
SEED, DURATION = 3, 6.0


# ---------------------------------------------------------------------------- the token itself

def test_signed_messages_verify_and_anything_else_is_refused():
    token, other = RunToken.new(), RunToken.new()
    trial = token.sign({"trial": 2, "seed": 3, "start_tick": 100, "robots": ["khepera1"]})
    assert token.verify(trial) is None
    assert "another run" in other.verify(trial)
    assert "no run token" in token.verify({"trial": 2, "start_tick": 100})
    forged = dict(trial, start_tick=150)                   # a copied auth on altered content
    assert token.verify(forged) is not None
    assert "hidden" in repr(token) and token.env()[next(iter(token.env()))] not in repr(token)


def test_signed_commands_verify_only_unaltered_on_their_topic():
    token = RunToken.new()
    msg = TwistStamped()
    msg.header.stamp.sec, msg.header.frame_id = 7, "base"
    msg.twist.linear.x, msg.twist.angular.z = 0.1, -0.5
    token.sign_command("/khepera1/cmd_vel", msg)
    assert base_frame(msg.header.frame_id) == "base"
    assert token.verify_command("/khepera1/cmd_vel", msg) is None
    assert token.verify_command("/khepera2/cmd_vel", msg) is not None    # not for another robot
    msg.twist.angular.z = 3.0                                            # a copied stamp, new wheels
    assert token.verify_command("/khepera1/cmd_vel", msg) is not None
    assert RunToken.new().verify_command("/khepera1/cmd_vel", TwistStamped()) is not None


def test_trial_gate_takes_the_runs_trials_in_order_only():
    token = RunToken.new()
    gate = TrialGate(token)
    first = token.sign({"trial": 1, "start_tick": 0})
    assert gate.refuse(first) is None
    gate.accepted(first)
    second = token.sign({"trial": 2, "start_tick": 80})
    assert gate.refuse(second) is None
    gate.accepted(second)
    assert "earlier trial" in gate.refuse(first)                         # a replay of trial 1
    assert gate.refuse({"trial": 3, "start_tick": 200}) is not None      # unsigned
    assert TrialGate(None).refuse({"trial": 3, "start_tick": 0}) is None  # nobody owns the node
    ack = json.loads(gate.ack(2, "/khepera1/wheels"))
    assert token.verify(ack) is None and ack["node"] == "/khepera1/wheels"


# ---------------------------------------------------------------------------- attacks on a run

def bringup(tmp_path, name, *extra):
    """Start a bringup run in a child process; returns (process, summary path)."""
    summary = tmp_path / f"{name}.json"
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    proc = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "bringup.py"), "foraging", "--seed", str(SEED),
                             "--rate", "1.0", "--duration", str(DURATION), "--quiet", "--summary", str(summary), *extra],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return proc, summary


def finish(proc, summary):
    out, _ = proc.communicate(timeout=240)
    assert proc.returncode == 0, out
    return json.loads(summary.read_text()), out


def default_qos_for(node, topic):
    """Default QoS; transient-local only where the run's subscribers demand it (so the
    attack reaches them both before and after the graph's QoS follows ROS defaults)."""
    qos = QoSProfile(depth=10)
    subs = node.get_subscriptions_info_by_topic(topic)
    if any(s.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for s in subs):
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return qos


class Outsider:
    """An rclpy node in this test process, on the run's domain."""

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node("outsider", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.procs = []
        self.clock = []
        self.node.create_subscription(Clock, "/clock", lambda m: self.clock.append(m.clock), QoSProfile(depth=10))

    def spin_until(self, cond, timeout=120.0):
        deadline = time.monotonic() + timeout
        while not cond() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        return cond()

    def wait_for_subscriber(self, topic):
        assert self.spin_until(lambda: self.node.get_subscriptions_info_by_topic(topic)), f"no subscriber on {topic}"
        return default_qos_for(self.node, topic)

    def wait_for_trial(self):
        assert self.spin_until(lambda: len(self.clock) >= 2), "the run did not start"

    def run(self, *args):
        proc, path = bringup(*args)
        self.procs.append(proc)
        return proc, path

    def close(self):
        for proc in self.procs:
            if proc.poll() is None:                # a failed test: stop its run
                proc.kill()
                proc.communicate()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    summary, _ = finish(*bringup(tmp_path_factory.mktemp("base"), "baseline"))
    assert summary["disturbed"] is False and not any(summary["interference"]["refused"].values())
    return summary


@pytest.fixture
def outsider():
    out = Outsider()
    yield out
    out.close()


def assert_refused_and_unchanged(summary, out, baseline, kind):
    assert summary["interference"]["refused"][kind] >= 1, summary["interference"]
    assert summary["disturbed"] is True
    assert summary["command_timeouts"] == 0
    assert summary["trajectory_sha256"] == baseline["trajectory_sha256"]
    assert summary["feedings"] == baseline["feedings"]
    assert "refused" in out and "disturbed from outside the run" in out


def test_a_trial_from_outside_is_refused(tmp_path, baseline, outsider):
    proc, path = outsider.run(tmp_path, "trial")
    qos = outsider.wait_for_subscriber("/sim/trial")
    pub = outsider.node.create_publisher(String, "/sim/trial", qos)
    outsider.wait_for_trial()
    now = outsider.clock[-1]
    tick = (now.sec * 1_000_000_000 + now.nanosec + 32_000_000) // 64_000_000
    pub.publish(String(data=json.dumps({"trial": 2, "seed": SEED, "start_tick": tick + 50, "robots": ["khepera1"]})))
    summary, out = finish(proc, path)
    assert_refused_and_unchanged(summary, out, baseline, "trial")
    assert "refused /sim/trial" in out                           # the schema nodes said so too


def test_a_reset_from_outside_is_refused(tmp_path, baseline, outsider):
    proc, path = outsider.run(tmp_path, "reset")
    client = outsider.node.create_client(Trigger, "/khepera_sim/reset")
    assert outsider.spin_until(client.service_is_ready)
    outsider.wait_for_trial()
    future = client.call_async(Trigger.Request())
    assert outsider.spin_until(future.done)
    assert future.result().success is False and "refused" in future.result().message
    summary, out = finish(proc, path)
    assert_refused_and_unchanged(summary, out, baseline, "reset")
    assert summary["sim_time"] == pytest.approx(baseline["sim_time"])      # one trial, not two mixed


def test_a_cmd_vel_of_the_current_tick_from_outside_is_refused(tmp_path, baseline, outsider):
    proc, path = outsider.run(tmp_path, "cmd")
    qos = outsider.wait_for_subscriber("/khepera1/cmd_vel")
    pub = outsider.node.create_publisher(TwistStamped, "/khepera1/cmd_vel", qos)
    outsider.wait_for_trial()
    sent = 0
    while sent < 20 and proc.poll() is None:
        seen = len(outsider.clock)
        outsider.spin_until(lambda: len(outsider.clock) > seen, timeout=2.0)
        msg = TwistStamped()
        msg.header.stamp = outsider.clock[-1]                  # the tick the simulator waits for
        msg.twist.linear.x, msg.twist.angular.z = 0.3, 4.0
        pub.publish(msg)
        sent += 1
    summary, out = finish(proc, path)
    assert_refused_and_unchanged(summary, out, baseline, "cmd_vel")


def test_teleop_is_refused_unless_enabled_then_it_drives(tmp_path, baseline, outsider):
    def drive(name, *extra):
        proc, path = outsider.run(tmp_path, name, *extra)
        qos = outsider.wait_for_subscriber("/khepera1/cmd_vel_teleop")
        pub = outsider.node.create_publisher(Twist, "/khepera1/cmd_vel_teleop", qos)
        outsider.wait_for_trial()
        for _ in range(10):
            pub.publish(Twist(linear=Vector3(x=0.0), angular=Vector3(z=3.0)))
            outsider.spin_until(lambda: False, timeout=0.1)
        return finish(proc, path)

    summary, out = drive("teleop_off")
    assert_refused_and_unchanged(summary, out, baseline, "cmd_vel_teleop")
    summary, out = drive("teleop_on", "--teleop")
    assert summary["interference"]["teleop_ticks"].get("khepera1", 0) > 0
    assert summary["disturbed"] is True
    assert summary["trajectory_sha256"] != baseline["trajectory_sha256"]
    assert "teleop in control of khepera1" in out
