"""Percept requests that go unanswered are sent again (schema_nodes.requests): the rule
without ROS, and a lost get_percept answer on real nodes that no longer costs the trial.

The lost answer: rmw_fastrtps drops a service answer when the server has not matched the
client's response reader within 100 ms (ros2/rmw_fastrtps#390, #467), which nothing a test
can do reliably brings about. The test stands a client in front of the real one that swallows
the first request of a memory's percept (what the drop looks like to the requester) and checks
the graph still settles every tick as it should, with no last-resort timeout.
"""
import threading

import pytest
from rclpy.task import Future

from schema_nodes.examples import LockstepDriver, toy_expected, toy_graph, toy_script
from schema_nodes.hosting import Host
from schema_nodes.requests import PerceptRequests

pytestmark = pytest.mark.timeout(180)
START = 5


class Done:
    """A stand-in future: done or not."""

    def __init__(self, done=False):
        self._done = done

    def done(self):
        return self._done


def test_an_unanswered_request_is_due_again_after_doubling_waits():
    reqs = PerceptRequests(resend_after=1.0)
    first = Done()
    reqs.sent((7, "memory"), first, now=10.0)
    assert reqs.due(10.9) == []
    assert reqs.due(11.0) == [((7, "memory"), first)]
    second = Done()
    reqs.resent((7, "memory"), second, now=11.0)
    assert reqs.due(12.9) == []                  # the wait doubled: 2 s
    assert reqs.due(13.0) == [((7, "memory"), second)]
    reqs.resent((7, "memory"), Done(), now=13.0)
    assert reqs.due(16.9) == [] and len(reqs.due(17.0)) == 1   # then 4 s


def test_answered_or_completed_requests_are_not_sent_again():
    reqs = PerceptRequests(resend_after=1.0)
    reqs.sent((3, "a"), Done(), now=0.0)
    reqs.sent((3, "b"), Done(done=True), now=0.0)   # answered, its callback not run yet
    reqs.answered((3, "a"))
    assert reqs.due(5.0) == []
    assert list(reqs) == [(3, "b")]


def test_due_requests_come_in_key_order_and_withdraw_keeps_what_it_is_told():
    reqs = PerceptRequests(resend_after=1.0)
    for key in [(5, "z"), (4, "b"), (5, "a")]:
        reqs.sent(key, Done(), now=0.0)
    assert [k for k, _ in reqs.due(1.0)] == [(4, "b"), (5, "a"), (5, "z")]
    gone = reqs.withdraw(keep=lambda k: k[0] > 4)
    assert [k for k, _ in gone] == [(4, "b")]
    assert sorted(reqs) == [(5, "a"), (5, "z")]
    assert len(reqs.withdraw()) == 2 and len(reqs) == 0


class SwallowFirst:
    """A service client that never sends its first request (its answer is lost) and passes
    every later call to the real client."""

    def __init__(self, client):
        self.client, self.swallowed = client, 0

    def call_async(self, request):
        if self.swallowed == 0:
            self.swallowed = 1
            return Future()              # never answered
        return self.client.call_async(request)

    def __getattr__(self, name):          # service_is_ready, remove_pending_request, ...
        return getattr(self.client, name)


def test_a_lost_percept_answer_is_asked_for_again_and_the_tick_settles_as_usual(capfd):
    """side_memory in a host of its own (another context: its percept goes by get_percept);
    the first answer to move_forward's request is lost. The commands are those of the healthy
    graph, with no percept timeout and no degraded tick."""
    graph = toy_graph()
    provider = "side_memory"
    rest = [f"toy/{n}" for n in graph.schemas if n != provider]
    nodes, stop = {}, threading.Event()

    def driver(ctx):
        nodes["d"] = LockstepDriver(ctx, "toy", toy_script(), start_tick=START, expected_acks=graph.schema_count())
        return nodes["d"]

    with Host(graph, mode="single", only=[f"toy/{provider}"], percept_topics=False,
              silent_timeout=60.0, percept_timeout=30.0) as alone:
        spinner = threading.Thread(target=lambda: alone.spin_until(stop.is_set, 150), daemon=True)
        spinner.start()
        try:
            with Host(graph, mode="single", extra_nodes=[driver], only=rest, percept_topics=False,
                      silent_timeout=60.0, percept_timeout=30.0) as host:
                askers = [n for n in host.nodes if provider in getattr(n, "_percept_clients", {})]
                assert askers, "no schema asks side_memory for its percept by service"
                for node in askers:
                    node._percept_clients[provider] = SwallowFirst(node._percept_clients[provider])
                assert host.spin_until(lambda: nodes["d"].done, 120), (nodes["d"].acks, nodes["d"].commands)
                degraded = sum(n.degraded_reports for n in host.nodes if hasattr(n, "degraded_reports"))
                swallowed = sum(node._percept_clients[provider].swallowed for node in askers)
        finally:
            stop.set()
            spinner.join(30)
    got = [(round(lin, 9), round(ang, 9)) for _, lin, ang in nodes["d"].commands]
    assert got == [(round(lin, 9), round(ang, 9)) for lin, ang, _, _ in toy_expected()]
    assert swallowed >= 1                     # a request was lost, and the graph did not notice
    assert degraded == 0 and nodes["d"].timeouts == 0
    assert "did not answer" not in capfd.readouterr().err
