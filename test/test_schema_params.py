"""Schema parameters as ROS parameters (issue 15, item 2; src/schema_nodes/parameters.py).

The toy graph runs in child processes (per-layer hosting); this test process asks
them with rclpy's parameter client, as `ros2 param list/get/describe/set` do: every
schema parameter is listed, described and readable, `use_sim_time` is on, a structural
parameter is refused with a reason, a bad value is refused by the schema itself, and an
accepted change is not applied to the running trial but to the next one.
"""

import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from schema_nodes.examples import LockstepDriver, toy_graph, toy_script
from schema_nodes.hosting import Host
from schema_nodes.parameters import ros_value

pytestmark = pytest.mark.timeout(900)


def test_values_that_are_not_ros_scalars_or_arrays_are_json():
    assert ros_value(0.5) == (0.5, False)
    assert ros_value(["a", "b"]) == (["a", "b"], False)
    assert ros_value([]) == ("[]", True)
    assert ros_value(None) == ("null", True)
    assert ros_value([1, 2.5]) == ("[1, 2.5]", True)
    assert ros_value({"b": 1, "a": [1]}) == ('{"a": [1], "b": 1}', True)


class Asker:
    """Parameter client calls, spinning the host until each answers."""

    def __init__(self, host, node):
        self.host, self.node = host, node

    def client(self, name):
        client = AsyncParameterClient(self.node, name)
        assert self.host.spin_until(lambda: client.services_are_ready(), 120), f"no parameter services on {name}"
        return client

    def wait(self, call):
        """``call()`` (a parameter client request), asked again while unanswered: a reply the
        server sends before it has matched this client's reply reader is lost (DDS discovery
        is not symmetric on a busy machine). Every request here is idempotent."""
        for _ in range(12):
            future = call()
            if self.host.spin_until(future.done, 10):
                return future.result()
        raise AssertionError("no answer to a parameter request in 120 s")


def run_trial(host, nodes, trial, start_tick, expected_acks, log=None):
    """One trial of the stand-in simulator: the first makes it, later ones reset it (a new
    /sim/trial from the same writers, as the real simulator's reset)."""
    driver = nodes.get("driver")
    if driver is None:
        driver = nodes["driver"] = LockstepDriver(host.context, "toy", toy_script(), start_tick=start_tick,
                                                  trial=trial, expected_acks=expected_acks, node_name="driver")
        host._add(driver)
    else:
        driver.new_trial(trial, start_tick)
    assert host.spin_until(lambda: driver.done, 300), \
        f"stuck: acks {sorted(driver.acks)}\n" + ("" if log is None else log.read_text()[-3000:])
    return [(round(lin, 9), round(ang, 9)) for _, lin, ang in driver.commands]


def test_ros_param_list_get_describe_set_from_another_process(tmp_path):
    graph = toy_graph()
    nodes = {}

    def asker(ctx):
        nodes["asker"] = Node("param_asker", context=ctx)
        return nodes["asker"]

    log = tmp_path / "children.log"
    with open(log, "w") as child_log, \
            Host(graph, mode="per-layer", extra_nodes=[asker], child_log=child_log) as host:
        ask = Asker(host, nodes["asker"])
        forward = ask.client("/toy/move_forward")
        names = ask.wait(lambda: forward.list_parameters()).result.names
        assert {"params.speed", "params.bend", "schema.threshold", "schema.class", "use_sim_time"} <= set(names)
        values = ask.wait(lambda: forward.get_parameters(["params.speed", "use_sim_time", "schema.kind"])).values
        assert [values[0].double_value, values[1].bool_value, values[2].string_value] == [0.1, True, "competence"]
        described = {d.name: d for d in ask.wait(lambda: forward.describe_parameters(["params.speed", "schema.threshold"]))
                     .descriptors}
        assert "next trial" in described["params.speed"].description
        assert described["params.speed"].type == ParameterType.PARAMETER_DOUBLE
        assert described["schema.threshold"].read_only

        first = run_trial(host, nodes, 1, 5, graph.schema_count(), log)
        assert (0.1, 0.0) in first

        def set_one(client, name, value):
            return ask.wait(lambda: client.set_parameters([Parameter(name, value=value)])).results[0]

        refused = set_one(forward, "schema.threshold", 2.0)
        assert not refused.successful and "read-only" in refused.reason
        refused = set_one(forward, "params.speed", "fast")                  # the ROS type is double
        assert not refused.successful and refused.reason
        refused = set_one(ask.client("/toy/ir_sensor"), "params.topic", "range_{i}")
        assert not refused.successful and "topics" in refused.reason      # subscribed at start-up
        accepted = set_one(forward, "params.speed", 0.05)
        assert accepted.successful         # (rclpy drops the reason of a success: the description says when)
        values = ask.wait(lambda: forward.get_parameters(["params.speed"])).values
        assert values[0].double_value == 0.05

        second = run_trial(host, nodes, 2, 5 + len(toy_script()), graph.schema_count(), log)
    forward_ticks = [i for i, c in enumerate(first) if c[0] == 0.1]
    assert forward_ticks and all(second[i][0] == 0.05 for i in forward_ticks)
    assert [c[1] for c in second] == [c[1] for c in first]                  # only the speed changed
