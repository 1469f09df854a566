"""The schema framework on real ROS nodes (private domain from conftest.py).

A toy graph (sensor -> sense -> drive -> competence -> actuator, plus a wander layer that
the avoid layer suppresses, and a memory) is driven tick by tick by a fake lockstep
simulator (examples.LockstepDriver) that publishes the six IR ranges and waits for cmd_vel.
"""
import json
import os
import signal
import threading
import time

import pytest
from geometry_msgs.msg import TwistStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import Trigger

from schema_nodes import codec
from schema_nodes.examples import FREE, LockstepDriver, toy_expected, toy_graph, toy_script
from schema_nodes.hosting import ChildFailed, Host
from schema_nodes.qos import LOCKSTEP_QOS

pytestmark = pytest.mark.timeout(180)     # a hang fails; a busy machine (four graphs a test) does not
START = 5                      # trial start tick: ticks 5..12


def _keep(store, text):
    """Append parsed JSON (the malformed-input test also publishes garbage on these topics)."""
    try:
        store.append(json.loads(text))
    except ValueError:
        pass


class Observer(Node):
    """What `ros2 topic echo` would show: every activation/percept topic, suppression, drive_in_control."""

    def __init__(self, context, graph):
        super().__init__("observer", context=context, start_parameter_services=False, enable_rosout=False)
        self.activation, self.percept, self.suppression, self.dic = {}, {}, [], []
        r = graph.robot
        for name in graph.schemas:
            self.create_subscription(String, f"/{r}/{name}/activation",
                                     lambda m, n=name: _keep(self.activation.setdefault(n, []), m.data),
                                     LOCKSTEP_QOS)
            self.create_subscription(String, f"/{r}/{name}/percept",
                                     lambda m, n=name: _keep(self.percept.setdefault(n, []), m.data),
                                     LOCKSTEP_QOS)
        for name in graph.names("drive"):
            self.create_subscription(String, f"/{r}/{name}/suppression", lambda m: _keep(self.suppression, m.data),
                                     LOCKSTEP_QOS)
        self.create_subscription(String, f"/{r}/drive_in_control", lambda m: _keep(self.dic, m.data),
                                 LOCKSTEP_QOS)

    def call(self, host, service, attempts=4):
        """One get_percept call. A request is sent again if its answer does not come: the
        client sees the server before the server has matched the client's response reader,
        and rmw_fastrtps then drops the answer after waiting 100 ms for that match
        (ros2/rmw_fastrtps#390, #467), which a busy machine's discovery can take longer than."""
        client = self.create_client(Trigger, service)
        assert host.spin_until(client.service_is_ready, 30)
        for _ in range(attempts):
            future = client.call_async(Trigger.Request())
            if host.spin_until(future.done, 10):
                return future.result()
            client.remove_pending_request(future)
        pytest.fail(f"{service}: no answer to {attempts} requests")


def run_toy(mode, script=None, extra=(), timeout=40, expected_acks=None, **host_kw):
    """Run the toy graph through ``script``; returns (driver, observer, host-status)."""
    graph = toy_graph()
    nodes = {}

    def driver(ctx):
        nodes["driver"] = LockstepDriver(ctx, graph.robot, script or toy_script(), start_tick=START,
                                         expected_acks=graph.schema_count() if expected_acks is None else expected_acks)
        return nodes["driver"]

    def observer(ctx):
        nodes["observer"] = Observer(ctx, graph)
        return nodes["observer"]

    with Host(graph, mode=mode, extra_nodes=[observer, *extra, driver], **host_kw) as host:
        assert host.spin_until(lambda: nodes["driver"].done, timeout), \
            f"stuck: acks {nodes['driver'].acks}, commands {nodes['driver'].commands}"
        # let the last drive_in_control / echo messages arrive (they are on their way when
        # the last command is; a hang guard, not a wait: the predicate ends it)
        n = len(nodes["driver"].script)
        host.spin_until(lambda: len(nodes["observer"].dic) >= n and len(nodes["driver"].drive_in_control) >= n, 60)
        nodes["sm"] = nodes["observer"].call(host, "/toy/side_memory/get_percept")
        nodes["wheels"] = nodes["observer"].call(host, "/toy/wheels/get_percept")
    return nodes


def commands(driver):
    return [(round(lin, 9), round(ang, 9)) for _, lin, ang in driver.commands]


@pytest.mark.parametrize("local_bus", [True, False])
def test_toy_graph_tick_by_tick_single_process(local_bus):
    nodes = run_toy("single", local_bus=local_bus)
    d, obs = nodes["driver"], nodes["observer"]
    expected = toy_expected()
    assert [t for t, _, _ in d.commands] == list(range(START, START + 8))
    assert commands(d) == [(lin, ang) for lin, ang, _, _ in expected]
    assert [(m["drive"], m["competence"]) for m in obs.dic] == [(dr, c) for _, _, dr, c in expected]
    assert [m["tick"] for m in obs.dic] == list(range(START, START + 8))
    # every schema publishes exactly one activation per tick, stamped with the tick
    for name in toy_graph().schemas:
        msgs = obs.activation[name]
        assert [m["tick"] for m in msgs] == list(range(START, START + 8)), name
        assert all(m["sender"] == name and m["stamp"] == pytest.approx(m["tick"] * 0.064) for m in msgs)
    levels = [m["level"] for m in obs.activation["avoid_drive"]]
    assert levels == [0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 0.0, 0.0]
    assert [m["level"] for m in obs.activation["move_drive"]] == [1.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0]
    # percept topic: published when a schema fires
    sides = [(m["tick"], m["percept"]["side"]) for m in obs.percept["obstacle_sense"]]
    assert sides == [(7, "left"), (8, "left"), (10, "right")]
    assert all(m["fired"] for m in obs.percept["obstacle_sense"])
    # suppression topics: one report per drive per tick, each on its drive's topic
    assert {m["sender"] for m in obs.suppression} == set(toy_graph().names("drive"))
    avoid = [m for m in obs.suppression if m["sender"] == "avoid_drive"]
    assert [m["active"] for m in avoid] == [False, False, True, True, False, True, False, False]
    assert avoid[0]["suppresses"] == ["move_drive"]
    # Trigger service: percept JSON with its stamp; the memory adds its previous state
    sm = nodes["sm"]
    body = json.loads(sm.message)
    assert body["tick"] == 12 and body["stamp"] == pytest.approx(12 * 0.064) and body["sender"] == "side_memory"
    assert body["percept"] == {"side": "right", "tick": 10} and body["previous"]["tick"] == 11
    assert sm.success is False                                         # did not fire at tick 12 (no obstacle)
    wheels = json.loads(nodes["wheels"].message)
    assert nodes["wheels"].success and wheels["percept"]["competence"] == "move_forward"


def test_same_commands_in_one_process_and_one_process_per_node():
    single = run_toy("single")["driver"]
    per_node = run_toy("per-node")["driver"]
    per_layer = run_toy("per-layer")["driver"]
    by_service = run_toy("per-node", percept_topics=False)["driver"]     # every percept by get_percept
    assert commands(single) == commands(per_node) == commands(per_layer) == commands(by_service) \
        == [(lin, ang) for lin, ang, _, _ in toy_expected()]
    assert [t for t, _, _ in single.commands] == [t for t, _, _ in per_node.commands]
    assert [(d.drive, d.competence) for d in single.drive_in_control] == \
        [(d.drive, d.competence) for d in per_node.drive_in_control]


@pytest.mark.parametrize("local_bus", [False, True])
def test_malformed_messages_are_logged_and_ignored(capfd, local_bus):
    """Garbage is logged and ignored, over DDS (local_bus=False; per-node and per-layer
    hosting work this way) and in one process, whose nodes subscribe to each other's topics
    too. There a well-formed report from outside for a schema hosted in the process is
    refused and logged (its reports come in-process): the trajectory stays the same."""
    garbage = ["not json", '{"tick": 6}', '{"tick": -1, "sender": "x", "level": 1}',
               '{"tick": 6, "sender": "obstacle_sense", "level": NaN}', "x" * 200000,
               '{"tick": 6, "sender": "intruder", "level": 1.0}',
               '{"tick": 6, "sender": "nobody", "active": true, "suppresses": []}']
    if local_bus:
        garbage += ['{"tick": 7, "sender": "obstacle_sense", "level": 1.0}',
                    '{"tick": 7, "sender": "avoid_drive", "active": true, "suppresses": ["move_drive"]}']

    def rogue(ctx):
        node = Node("rogue", context=ctx, start_parameter_services=False, enable_rosout=False)
        pubs = [node.create_publisher(String, t, LOCKSTEP_QOS) for t in
                ("/toy/obstacle_sense/activation", "/toy/ir_sensor/percept", "/toy/avoid_drive/suppression",
                 "/toy/side_memory/activation")]
        state = {"i": 0}

        def spam():
            text = garbage[state["i"] % len(garbage)]
            state["i"] += 1
            for pub in pubs:
                pub.publish(String(data=text))
        for _ in garbage:              # all kinds at once (transient local: late matches get them too)
            spam()
        node.create_timer(0.01, spam)  # and more while the graph runs
        return node

    nodes = run_toy("single", extra=[rogue], local_bus=local_bus)
    assert commands(nodes["driver"]) == [(lin, ang) for lin, ang, _, _ in toy_expected()]
    err = capfd.readouterr().err
    assert "ignoring malformed message on /toy/obstacle_sense/activation" in err
    assert "ignoring malformed suppression message on /toy/avoid_drive/suppression" in err
    assert "ignoring activation from 'intruder'" in err
    assert "ignoring a suppression report from 'nobody' on the topic of 'avoid_drive'" in err
    if local_bus:       # percepts are read in-process (and by get_percept): no percept-topic reader
        assert "refusing a report of obstacle_sense for tick 7 on /toy/obstacle_sense/activation " \
               "from outside this process" in err
        assert "refusing a report of avoid_drive for tick 7 on /toy/avoid_drive/suppression" in err
    else:
        assert "ignoring malformed message on /toy/ir_sensor/percept" in err


def test_unanswered_percept_service_and_silent_source_time_out(capfd):
    """side_memory is replaced by a stub whose service never answers in time and which never
    publishes activation: the graph keeps running, treating it as not firing."""
    release = threading.Event()
    holder = {}

    def stub(ctx):
        node = Node("side_memory", namespace="/toy", context=ctx, start_parameter_services=False,
                    enable_rosout=False)
        node.create_publisher(String, "/toy/side_memory/activation", LOCKSTEP_QOS)   # matched, silent
        node.create_subscription(String, "/toy/obstacle_sense/activation", lambda m: None, LOCKSTEP_QOS)
        node.create_subscription(String, "/toy/obstacle_sense/percept", lambda m: None, LOCKSTEP_QOS)

        def never(request, response):
            release.wait(10)
            return response
        node.create_service(Trigger, "/toy/side_memory/get_percept", never)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        holder["thread"] = threading.Thread(target=ex.spin, daemon=True)
        holder["thread"].start()
        holder["ex"] = ex
        return Node("stub_placeholder", context=ctx, start_parameter_services=False, enable_rosout=False)

    graph = toy_graph()
    only = [f"toy/{n}" for n in graph.schemas if n != "side_memory"]
    try:
        nodes = {}

        def driver(ctx):
            nodes["d"] = LockstepDriver(ctx, "toy", toy_script(), start_tick=START, expected_acks=len(only))
            return nodes["d"]
        with Host(graph, mode="single", extra_nodes=[stub, driver], only=only, silent_timeout=0.5,
                  percept_timeout=0.2) as host:
            assert host.spin_until(lambda: nodes["d"].done, 30), (nodes["d"].acks, nodes["d"].commands)
            got = commands(nodes["d"])
    finally:
        release.set()
        if "ex" in holder:
            holder["ex"].shutdown(2)
    # move_forward sees no memory (None) -> straight ahead; everything else as usual
    assert got == [(lin, 0.0 if c == "move_forward" else ang) for lin, ang, _, c in toy_expected()]
    assert nodes["d"].timeouts == 0
    err = capfd.readouterr().err
    assert "source side_memory silent" in err
    assert "percept service of side_memory did not answer" in err
    assert err.count("percept service of side_memory did not answer") == 1      # logged once


def test_a_source_in_its_own_process_that_leaves_the_graph_is_gone_not_waited_for(tmp_path, capfd):
    """Mixed hosting: obstacle_sense runs on its own (``python -m schema_nodes.host``, as a
    user's schema would), the rest in one process. When it stops, its node leaves the ROS
    graph and the others count it as not firing from the first tick it did not report,
    long before their last-resort timeouts (set to 10 minutes here); the tick is degraded."""
    import subprocess
    import sys
    graph = toy_graph()
    path = tmp_path / "toy.json"
    path.write_text(json.dumps(graph.to_dict()))
    child = subprocess.Popen([sys.executable, "-m", "schema_nodes.host", "--graph", str(path),
                              "--only", "toy/obstacle_sense"], start_new_session=True,
                             env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
    nodes = {}
    degraded = []

    def driver(ctx):
        nodes["d"] = LockstepDriver(ctx, "toy", [FREE] * 60, start_tick=START, command_timeout=600.0,
                                    expected_acks=graph.schema_count())
        return nodes["d"]

    def listener(ctx):
        node = Node("degraded_listener", context=ctx, start_parameter_services=False, enable_rosout=False)
        node.create_subscription(String, "/sim/degraded", lambda m: degraded.append(json.loads(m.data)),
                                 LOCKSTEP_QOS)
        return node
    only = [f"toy/{n}" for n in graph.schemas if n != "obstacle_sense"]
    try:
        with Host(graph, mode="single", extra_nodes=[listener, driver], only=only, silent_timeout=600.0,
                  percept_timeout=300.0) as host:
            assert host.spin_until(lambda: len(nodes["d"].commands) >= 10, 40), nodes["d"].acks
            os.killpg(child.pid, signal.SIGTERM)             # it stops: its node leaves the graph
            child.wait(30)
            assert host.spin_until(lambda: nodes["d"].done, 40), nodes["d"].commands[-3:]
            host.spin_until(lambda: len(degraded) >= 2, 60)      # hang guard
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait(10)
    assert nodes["d"].timeouts == 0 and len(nodes["d"].commands) == 60
    # Its only receivers of every tick say so (turn_away asks it only when avoid_drive fires).
    assert {(d["node"], "obstacle_sense left the ROS graph" in d["reason"]) for d in degraded} >= {
        ("/toy/avoid_drive", True), ("/toy/side_memory", True)}
    assert not [d for d in degraded if "silent" in d["reason"] or "unanswered" in d["reason"]]
    err = capfd.readouterr().err
    assert "obstacle_sense is gone from tick" in err


def test_a_node_that_cannot_ack_yet_sends_notes_of_growing_readiness_then_its_ack(tmp_path):
    """obstacle_sense (its own process, as a user's schema would be) starts only after the rest
    has received the trial: the nodes that need it cannot ack and tell the simulator, on
    /sim/trial_ack, how many of their start conditions hold and what they wait for - each
    node's notes with ever more readiness, all before its ack (the simulator's start_timeout
    counts from such progress); once it runs, every node acks and the trial runs."""
    import subprocess
    import sys
    graph = toy_graph()
    path = tmp_path / "toy.json"
    path.write_text(json.dumps(graph.to_dict()))
    nodes, acks = {}, []

    def driver(ctx):
        nodes["d"] = LockstepDriver(ctx, "toy", [FREE] * 8, start_tick=START, expected_acks=graph.schema_count())
        return nodes["d"]

    def listener(ctx):
        node = Node("ack_listener", context=ctx, start_parameter_services=False, enable_rosout=False)
        node.create_subscription(String, "/sim/trial_ack", lambda m: acks.append(json.loads(m.data)), LOCKSTEP_QOS)
        return node

    def waiting_for_it(m):
        return m["node"] == "/toy/avoid_drive" and "waiting" in m and "obstacle_sense" in m["waiting"]
    only = [f"toy/{n}" for n in graph.schemas if n != "obstacle_sense"]
    child = None
    try:
        with Host(graph, mode="single", extra_nodes=[listener, driver], only=only) as host:
            assert host.spin_until(lambda: any(waiting_for_it(m) for m in acks), 60), acks
            child = subprocess.Popen([sys.executable, "-m", "schema_nodes.host", "--graph", str(path),
                                      "--only", "toy/obstacle_sense"], start_new_session=True,
                                     env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
            assert host.spin_until(lambda: nodes["d"].done, 90), (nodes["d"].acks, acks[-3:])
    finally:
        if child is not None:
            os.killpg(child.pid, signal.SIGTERM)
            try:
                child.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(child.pid, signal.SIGKILL)
                child.wait(10)
    by_node = {}
    for m in acks:
        by_node.setdefault(m["node"], []).append(m)
    assert set(by_node) == {f"/toy/{n}" for n in graph.schemas}
    for node, msgs in by_node.items():
        *notes, last = msgs
        assert "waiting" not in last, (node, msgs)                 # the ack comes last, once
        assert all("waiting" in m for m in notes), (node, msgs)
        readiness = [m["ready"] for m in notes]
        assert readiness == sorted(set(readiness)), (node, readiness)   # strictly growing
    assert len(nodes["d"].commands) == 8 and nodes["d"].timeouts == 0


def test_killing_a_child_stops_all_and_reports_failure():
    graph = toy_graph()
    nodes = {}

    def driver(ctx):
        nodes["d"] = LockstepDriver(ctx, "toy", [FREE] * 100000, start_tick=0, expected_acks=graph.schema_count())
        return nodes["d"]

    host = Host(graph, mode="per-node", extra_nodes=[driver], child_log=open(os.devnull, "w"))
    try:
        pids = host.pids()
        assert len(pids) == graph.schema_count()
        assert host.spin_until(lambda: len(nodes["d"].commands) >= 5, 40)
        victim = host.supervisor.children["toy.obstacle_sense"].pid
        os.kill(victim, signal.SIGKILL)
        with pytest.raises(ChildFailed, match="obstacle_sense"):
            host.spin_until(lambda: False, 10)
    finally:
        status = host.shutdown()
    assert status == 1
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
