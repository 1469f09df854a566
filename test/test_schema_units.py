"""Schema framework without ROS: schema kinds, tick protocol, memory buffering, suppression, codec."""
import json
import math

import pytest

from schema_nodes import Context, Drive, Memory, Sense, SchemaStateError
from schema_nodes import codec
from schema_nodes.schema import Schema
from schema_nodes.tick import (MEMORY_CURRENT, MEMORY_PREVIOUS, NOT_LOCAL, PRECEDING, Evaluate, Log, ProtocolSpec,
                               Request, TickProtocol)


class Near(Sense):
    """Test sense: fires when the source percept says near."""
    defaults = {"near": 0.03}

    def evaluate(self, ctx):
        p = ctx.percept("src")
        return {"near": True} if p is not None and p["d"] < ctx.params["near"] else None


class Sticky(Sense):
    """Tries to keep state on the instance: must be impossible."""

    def evaluate(self, ctx):
        self.last = ctx.tick
        return {}


class Counter(Memory):
    """Counts activations."""

    def evaluate(self, ctx, state):
        return {"n": (state or {"n": 0})["n"] + 1}


def spec(name="s", kind="sense", threshold=1.0, sources=None, **kw):
    return ProtocolSpec(name, kind, threshold, sources if sources is not None else {"a": 1.0, "b": 0.5}, **kw)


def evaluations(actions):
    return [a for a in actions if isinstance(a, Evaluate)]


# ---------------------------------------------------------------- schema kinds

def test_params_defaults_override_and_unknown_rejected():
    s = Near("near_sense", params={"near": 0.02})
    assert s.params["near"] == 0.02 and Near("x").params["near"] == 0.03
    assert s.threshold == 1.0 and Drive("d", threshold=0).threshold == 0.0
    with pytest.raises(ValueError, match="unknown parameters"):
        Near("y", params={"far": 1})


def test_fire_and_no_fire_from_evaluate():
    s = Near("n")
    fire = Context(tick=3, params=s.params, percepts={"src": {"d": 0.01}})
    calm = Context(tick=3, params=s.params, percepts={"src": {"d": 0.5}})
    assert s.evaluate(fire) == {"near": True}
    assert s.evaluate(calm) is None
    assert s.evaluate(Context(tick=3, params=s.params)) is None        # source did not fire


def test_non_memory_schema_cannot_keep_state():
    s = Sticky("sticky")
    with pytest.raises(SchemaStateError, match="only memory"):
        s.evaluate(Context(tick=1))
    with pytest.raises(SchemaStateError):
        s.threshold = 5
    with pytest.raises(SchemaStateError):
        Counter("c").count = 1                # memories too: their state lives in the framework
    ctx = Context(tick=1, params={"a": [1, 2]}, percepts={"p": {"x": [1]}})
    with pytest.raises(SchemaStateError):
        ctx.tick = 2
    with pytest.raises(TypeError):
        ctx.params["a"] = 3                   # read-only params
    with pytest.raises(TypeError):
        ctx.percept("p")["x"] = 0             # read-only percepts


def test_context_fields():
    ctx = Context(tick=10, start_tick=5, level=1.5, levels={"a": 1.0}, weights={"a": 1.5}, robot="r", name="n")
    assert ctx.stamp == pytest.approx(0.64) and ctx.time == pytest.approx(5 * 0.064)
    assert ctx.weighted("a") == 1.5 and ctx.weighted("zzz") == 0.0


def test_schema_round_trip_as_data():
    s = Near("n", threshold=0.7, weight=2.0, params={"near": 0.01})
    again = Schema.from_dict(json.loads(json.dumps(s.to_dict())))
    assert type(again) is Near and again.to_dict() == s.to_dict()


# ---------------------------------------------------------------- tick protocol

def test_threshold_reached_only_with_enough_weighted_activation():
    p = TickProtocol(spec(threshold=1.0))
    assert p.on_activation("a", 1, 0.0, 0.0) == []                     # waits for b
    [ev] = evaluations(p.on_activation("b", 1, 1.0, 0.0))              # 0*1 + 1*0.5 = 0.5 < 1
    assert not ev.run and ev.level == 0.5
    p.on_activation("a", 2, 1.0, 0.0)
    [ev] = evaluations(p.on_activation("b", 2, 0.0, 0.0))              # 1.0 >= 1
    assert ev.run and ev.level == 1.0 and ev.levels == {"a": 1.0, "b": 0.0}


def test_threshold_zero_runs_every_tick():
    p = TickProtocol(spec(threshold=0.0, sources={"a": 1.0}))
    [ev] = evaluations(p.on_activation("a", 4, 0.0, 0.0))
    assert ev.run


def test_ticks_settle_in_order_and_stale_ticks_dropped():
    p = TickProtocol(spec(sources={"a": 1.0}))
    p.reset(10)
    assert p.on_activation("a", 9, 1.0, 0.0) == []                     # before start_tick
    acts = p.on_activation("a", 11, 1.0, 0.0)
    assert [e.tick for e in evaluations(acts)] == [11]
    assert p.on_activation("a", 11, 1.0, 0.0) == []                    # duplicate
    assert p.on_activation("a", 10, 1.0, 0.0) == []                    # late: already past


def test_percept_requests_skip_sources_that_did_not_fire():
    p = TickProtocol(spec(sources={"a": 1.0, "b": 1.0}, threshold=1.0,
                          providers={"a": PRECEDING, "b": PRECEDING, "m": MEMORY_PREVIOUS}))
    p.on_activation("a", 1, 0.0, 0.0)
    acts = p.on_activation("b", 1, 1.0, 0.0)
    [req] = [a for a in acts if isinstance(a, Request)]
    assert set(req.providers) == {"b", "m"}                             # a published level 0
    p.on_percept("b", 1, codec.Percept(1, "b", True, {"x": 1}, None), 0.0)
    [ev] = evaluations(p.on_percept("m", 1, codec.Percept(0, "m", False, {"s": 0}, (0, None)), 0.0))
    assert ev.percepts == {"a": None, "b": {"x": 1}, "m": {"s": 0}}


def test_in_process_providers_are_read_when_the_tick_completes_and_only_others_are_requested():
    p = TickProtocol(spec(sources={"a": 1.0, "b": 1.0}, threshold=1.0,
                          providers={"a": PRECEDING, "b": PRECEDING, "m": MEMORY_PREVIOUS, "dead": PRECEDING}))
    answers = {"a": codec.Percept(1, "a", True, {"y": 2}, None), "b": codec.Percept(1, "b", True, {"x": 1}, None),
               "m": codec.Percept(1, "m", True, {"s": 1}, (0, {"s": 0})),     # settled 1: read its end of 0
               "dead": None}                                                 # a killed in-process provider
    asked = []

    def local_answer(prov):
        asked.append(prov)
        return answers.get(prov, NOT_LOCAL)
    p.local_answer = local_answer
    p.on_activation("a", 1, 1.0, 0.0)
    [ev] = evaluations(p.on_activation("b", 1, 1.0, 0.0))                 # no round trip
    assert ev.percepts == {"a": {"y": 2}, "b": {"x": 1}, "m": {"s": 0}, "dead": None}
    assert asked == ["a", "b", "m", "dead"]
    # A provider not in this process is requested; the others are still read at once.
    del answers["m"]
    p.on_activation("a", 2, 0.0, 0.0)                                   # a did not fire: not read
    acts = p.on_activation("b", 2, 1.0, 0.0)
    assert [a.providers for a in acts if isinstance(a, Request)] == [("m",)]
    [log] = [a for a in acts if isinstance(a, Log)]                     # b's answer is of tick 1
    assert "expected 2" in log.message
    [ev] = evaluations(p.on_percept("m", 2, codec.Percept(1, "m", False, {"s": 1}, (0, None)), 0.0))
    assert ev.percepts == {"a": None, "b": None, "m": {"s": 1}, "dead": None}


def test_percepts_from_topic_for_direct_sources():
    p = TickProtocol(spec(sources={"a": 1.0}, providers={"a": PRECEDING}, topic_providers=("a",)))
    p.on_published_percept("a", codec.Percept(1, "a", True, {"v": 2}, None), 0.0)
    [ev] = evaluations(p.on_activation("a", 1, 1.0, 0.0))               # no Request needed
    assert ev.percepts == {"a": {"v": 2}}
    assert evaluations(p.on_activation("a", 2, 1.0, 0.0)) == []          # waits for the topic
    [ev] = evaluations(p.on_published_percept("a", codec.Percept(2, "a", True, {"v": 3}, None), 0.0))
    assert ev.percepts == {"a": {"v": 3}}


def test_memory_double_buffering_rules():
    """A memory's answer depends only on the tick asked about, never on timing."""
    p = TickProtocol(spec(providers={"m": MEMORY_PREVIOUS, "c": MEMORY_CURRENT}))
    out = []
    not_started = codec.Percept(4, "m", True, {"v": "end of 4"}, (3, {"v": "end of 3"}))
    already_done = codec.Percept(5, "m", True, {"v": "end of 5"}, (4, {"v": "end of 4"}))
    # requester at tick 5 that the memory does not precede: state at the end of tick 4 either way
    assert p._read("m", 5, not_started, out) == {"v": "end of 4"}
    assert p._read("m", 5, already_done, out) == {"v": "end of 4"}
    # requester preceded by the memory: the state at the end of tick 5 (fired or not)
    assert p._read("c", 5, already_done, out) == {"v": "end of 5"}
    assert p._read("c", 5, already_done._replace(fired=False), out) == {"v": "end of 5"}


def test_memory_imprinting_across_ticks():
    """Memory state threads through ticks via evaluate(ctx, state) -> new_state (as node.py does)."""
    m = Counter("c")
    state = None
    for tick in range(3):
        state = m.evaluate(Context(tick=tick), state)
    assert state == {"n": 3}


def test_a_repeated_report_does_not_complete_a_tick():
    """Each source, waited-for schema, suppressor and input counts once per tick: a second
    report of the same sender (an input: its newer reading, which wins) fills no other gap."""
    p = TickProtocol(spec(kind="drive", threshold=0.0, sources={"a": 1.0, "b": 1.0}, waits=("w",),
                          suppressors=("d",)))
    for _ in range(3):
        assert evaluations(p.on_activation("a", 1, 1.0, 0.0)) == []
        assert evaluations(p.on_activation("w", 1, 1.0, 0.0)) == []
        assert evaluations(p.on_suppression("d", 1, False, (), 0.0)) == []
    [ev] = evaluations(p.on_activation("b", 1, 0.5, 0.0))
    assert ev.levels == {"a": 1.0, "b": 0.5} and ev.reports == {"d": (False, ())}
    sensor = TickProtocol(spec(kind="sensor", sources={}, inputs=("left", "right")))
    assert evaluations(sensor.on_input("left", 1, "old", 0.0)) == []
    assert evaluations(sensor.on_input("left", 1, "new", 0.0)) == []
    [ev] = evaluations(sensor.on_input("right", 1, "r", 0.0))
    assert ev.run and ev.inputs == {"left": "new", "right": "r"}


def test_silent_source_times_out_as_level_zero_logged_once():
    p = TickProtocol(spec(sources={"a": 1.0, "b": 1.0}, threshold=1.0, silent_timeout=0.5))
    assert evaluations(p.on_activation("a", 1, 1.0, 0.0)) == []
    assert p.poll(0.2) == []
    acts = p.poll(0.6)
    [ev] = evaluations(acts)
    assert ev.run and ev.levels == {"a": 1.0, "b": 0.0}
    logs = [a for a in acts if isinstance(a, Log)]
    assert len(logs) == 1 and "source b silent" in logs[0].message
    # Known silent now (issue 7): the next tick does not wait for b again, and says nothing.
    acts = p.on_activation("a", 2, 1.0, 1.0)
    [ev] = evaluations(acts)
    assert ev.levels == {"a": 1.0, "b": 0.0} and not any(isinstance(a, Log) for a in acts)   # logged once
    # b reports again: it is waited for again (timeout measured from the latest report).
    acts = p.on_activation("b", 3, 1.0, 2.0)
    assert any(isinstance(a, Log) and "reports again" in a.message for a in acts) and not evaluations(acts)
    p.on_activation("b", 4, 1.0, 2.0)
    assert evaluations(p.on_activation("a", 3, 1.0, 2.1))
    assert evaluations(p.on_activation("a", 4, 1.0, 2.1))
    p.on_activation("a", 5, 1.0, 3.0)
    assert p.poll(3.4) == []                                          # measured from the latest report
    acts = p.poll(3.6)
    assert evaluations(acts) and any(isinstance(a, Log) for a in acts)


def test_unanswered_percept_times_out_as_not_fired():
    p = TickProtocol(spec(sources={"a": 1.0}, providers={"a": PRECEDING}, percept_timeout=0.3))
    assert [a for a in p.on_activation("a", 1, 1.0, 0.0) if isinstance(a, Request)]
    acts = p.poll(0.4)
    [ev] = evaluations(acts)
    assert ev.run and ev.percepts == {"a": None}
    assert any("did not answer" in a.message for a in acts if isinstance(a, Log))
    assert p.on_percept("a", 1, codec.Percept(1, "a", True, {}, None), 0.5) == []   # late answer ignored


def test_suppression_chain_a_suppresses_b_suppresses_c():
    """A suppressed drive is not active, so it does not suppress: A active -> B off -> C runs."""
    drives = {n: TickProtocol(ProtocolSpec(n, "drive", 0.0, {"s": 1.0}, suppressors=sup))
              for n, sup in (("A", ()), ("B", ("A",)), ("C", ("B",)))}
    targets = {"A": ("B",), "B": ("C",), "C": ()}
    active = {}
    for name in ("A", "B", "C"):
        proto = drives[name]
        acts = proto.on_activation("s", 1, 1.0, 0.0)
        for sup in proto.spec.suppressors:
            acts += proto.on_suppression(sup, 1, active[sup], targets[sup], 0.0)
        [ev] = evaluations(acts)
        active[name] = ev.run                 # an evaluated (always-firing) drive is active
    assert active == {"A": True, "B": False, "C": True}
    # and with A quiet, B runs and suppresses C
    b, c = (TickProtocol(drives[n].spec) for n in ("B", "C"))
    b.on_activation("s", 2, 1.0, 0.0)
    [evb] = evaluations(b.on_suppression("A", 2, False, ("B",), 0.0))
    c.on_activation("s", 2, 1.0, 0.0)
    [evc] = evaluations(c.on_suppression("B", 2, evb.run, ("C",), 0.0))
    assert evb.run and not evc.run and evc.suppressed


# ---------------------------------------------------------------- codec

def test_tick_stamp_round_trip():
    for k in (0, 1, 7, 123456, 10 ** 9):
        assert codec.stamp_ns(k) == k * 64_000_000
        assert codec.tick_of(codec.to_time_msg(k)) == k
        assert codec.tick_of(codec.stamp_s(k)) == k
    with pytest.raises(codec.CodecError):
        codec.tick_of(-1)


@pytest.mark.parametrize("text", [
    "not json", "[]", '{"tick": 1, "sender": "a"}', '{"tick": "1", "sender": "a", "level": 1}',
    '{"tick": -3, "sender": "a", "level": 1}', '{"tick": 1, "sender": "a", "level": NaN}',
    '{"tick": 1, "sender": "a", "level": Infinity}', '{"tick": 1, "sender": "", "level": 1}',
    '{"tick": true, "sender": "a", "level": 1}', '{"tick": 1, "sender": "a", "level": "high"}',
    '{"tick": 1, "sender": "' + "a" * 100000 + '", "level": 1}',
])
def test_malformed_activation_rejected(text):
    with pytest.raises(codec.CodecError):
        codec.decode_activation(text)


def test_codec_round_trips_and_rejections():
    a = codec.decode_activation(codec.encode_activation(3, "x", 0.5))
    assert a == codec.Activation(3, "x", 0.5)
    assert json.loads(codec.encode_activation(3, "x", 0.5))["stamp"] == pytest.approx(0.192)
    s = codec.decode_suppression(codec.encode_suppression(2, "d", True, ["b", "a"]))
    assert s.active and s.suppresses == ("a", "b")
    p = codec.decode_percept(codec.encode_percept(2, "m", True, {"x": 1}, (1, None)))
    assert p.previous == (1, None) and p.percept == {"x": 1}
    d = codec.decode_drive_in_control(codec.encode_drive_in_control(2, None, None))
    assert d.drive is None
    with pytest.raises(codec.CodecError):
        codec.encode_activation(1, "x", math.nan)
    with pytest.raises(codec.CodecError):
        codec.encode_percept(1, "x", True, {"v": math.inf})
    with pytest.raises(codec.CodecError):
        codec.decode_suppression('{"tick": 1, "sender": "d", "active": 1, "suppresses": []}')
    with pytest.raises(codec.CodecError):
        codec.decode_percept('{"tick": 1, "sender": "d", "fired": true}')


def test_log_limiter_rate_limits():
    lines = []

    class Logger:
        def warning(self, m):
            lines.append(m)
    lim = codec.LogLimiter(Logger(), period=60)
    for _ in range(100):
        lim.warn("k", "bad")
    lim.warn("other", "worse")
    assert lines == ["bad", "worse"]


def test_a_trial_ack_needs_each_reader_in_the_graph_by_name_or_among_the_unnamed():
    """The graph names an endpoint's node only once that node's participant has said which
    endpoints are its own; until then (minutes, under load) it is "_NODE_NAME_UNKNOWN_"."""
    from schema_nodes.node import covers
    unnamed = "_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_"
    assert covers(["/k/a", "/k/b"], ["/k/a", "/k/b"])
    assert covers([unnamed, unnamed], ["/k/a", "/k/b"])
    assert covers(["/k/a", unnamed, "/echo"], ["/k/a", "/k/b"])
    assert not covers(["/k/a", "/echo"], ["/k/a", "/k/b"])        # /k/b is not there
    assert not covers(["/k/a"], ["/k/a", "/k/b"])
    assert not covers([unnamed], ["/k/a", "/k/b"])
    assert covers([], [])
