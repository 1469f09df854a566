"""Fault specs (parsing, validation, scheduling) and the simulator's sensor faults, without ROS."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from khepera_sim.faults import SensorFault, SensorFaults
from khepera_sim.world import World
from schema_nodes.tick import Log, ProtocolSpec, TickProtocol, Evaluate, Request, PRECEDING
from experiment_harness import faults
from experiment_harness import runconfig

ROOT = Path(__file__).resolve().parents[1]


def test_parse_the_four_kinds():
    assert faults.parse("kill:position_sense@30") == faults.Fault("kill", "position_sense", 30.0)
    assert faults.parse("blind:camera@0") == faults.Fault("blind", "camera", 0.0)
    assert faults.parse("stuck:ir_2@10s") == faults.Fault("stuck", "ir_2", 10.0)
    assert faults.parse("noise:ir@0:x3") == faults.Fault("noise", "ir", 0.0, 3.0)
    assert faults.parse("noise:ir@0:x3").spec == "noise:ir@0:x3"


@pytest.mark.parametrize("spec, words", [
    ("kill:position_sense", "malformed"), ("explode:camera@1", "unknown kind"), ("blind:ir@1", "valid: camera"),
    ("stuck:ir_7@1", "ir_0, ir_1"), ("noise:ir@1", "needs a factor"), ("noise:ir@1:xq", "not a number"),
    ("kill:a@-1", ">= 0"), ("kill:a@nan", "finite"), ("kill:a@inf", "finite"), ("stuck:ir_1@1:x2", "only noise"),
    ("", "malformed"),
])
def test_malformed_specs_are_refused_in_one_line(spec, words):
    with pytest.raises(faults.FaultSpecError) as err:
        faults.parse(spec)
    assert words in str(err.value) and "\n" not in str(err.value)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=40))
def test_parse_never_raises_anything_but_fault_spec_error(text):
    try:
        f = faults.parse(text)
    except faults.FaultSpecError:
        return
    assert faults.parse(f.spec) == f


def test_unknown_schema_lists_the_valid_names():
    cfg = runconfig.load("foraging")
    graphs = runconfig.build_graphs("foraging", "random_wandering", cfg)
    faults.validate([faults.parse("kill:obstacle_sense@1")], graphs)
    with pytest.raises(faults.FaultSpecError) as err:
        faults.validate([faults.parse("kill:position_sense@1")], graphs)
    assert "unknown schema 'position_sense'" in str(err.value) and "obstacle_sense" in str(err.value)
    assert faults.kill_targets([faults.parse("kill:obstacle_sense@1")], graphs) == [("khepera1", "obstacle_sense")]


@pytest.mark.parametrize("script", ["bringup.py", "evaluate.py"])
def test_cli_refuses_bad_fault_with_exit_2(script):
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / script), "foraging", "--fault", "kill:nope@3"]
                          + (["--strategies", "approach_general_feeder_position"] if script == "evaluate.py" else []),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "unknown schema 'nope'" in lines[0] and "position_sense" in lines[0]


# ------------------------------------------------------------------ simulator sensor faults

def _run(world_faults, ticks=40, seed=3):
    world = World(seed=seed)
    world.faults = SensorFaults(world_faults) if world_faults else None
    out = []
    for _ in range(ticks):
        r = world.sense()["khepera1"]
        out.append(r)
        world.step({"khepera1": (0.05, 0.3)})
    return out


def test_blind_camera_is_black_from_its_time_and_nothing_changes_before():
    clean, blind = _run([]), _run([SensorFault("blind", "camera", at=1.0)])
    k = int(round(1.0 / 0.064))
    for a, b in zip(clean[:k], blind[:k]):
        assert np.array_equal(a.image, b.image)
    assert all(not b.image.any() for b in blind[k:])
    assert all(np.array_equal(a.ir_range, b.ir_range) for a, b in zip(clean, blind))   # same noise draws


def test_stuck_ir_repeats_its_last_value():
    clean, stuck = _run([]), _run([SensorFault("stuck", "ir_2", at=1.0)])
    k = 16                                         # first tick with time >= 1.0 s (16 * 64 ms = 1.024 s)
    assert clean[k - 1].ir_value[2] == stuck[k - 1].ir_value[2]
    assert all(s.ir_value[2] == clean[k - 1].ir_value[2] for s in stuck[k:])
    assert all(np.array_equal(np.delete(c.ir_value, 2), np.delete(s.ir_value, 2)) for c, s in zip(clean, stuck))


def test_noise_factor_scales_ir_noise():
    world = World(seed=1)
    world.set_pose("khepera1", 0.7, 0.0, 0.0)      # facing the east wall, 5 cm: IR in range
    base = world.sense()["khepera1"]
    world2 = World(seed=1)
    world2.faults = SensorFaults([SensorFault("noise", "ir", 0.0, 3.0)])
    world2.set_pose("khepera1", 0.7, 0.0, 0.0)
    noisy = world2.sense()["khepera1"]
    true = world.ir.value(base.ir_distance)
    seen = true > 0
    assert seen.any()
    dev, dev3 = base.ir_value[seen] - true[seen], noisy.ir_value[seen] - true[seen]
    unclipped = (noisy.ir_value[seen] < world.ir.max_value) & (base.ir_value[seen] < world.ir.max_value)
    assert np.allclose(dev3[unclipped], 3 * dev[unclipped])


# ------------------------------------------------------------------ dead sources in the tick protocol

def _spec(**kw):
    base = dict(name="me", kind="sense", threshold=0.0, sources={"a": 1.0, "b": 1.0}, silent_timeout=1.0,
                percept_timeout=0.5)
    base.update(kw)
    return ProtocolSpec(**base)


def test_known_dead_source_is_not_waited_for_again_and_is_logged_once():
    p = TickProtocol(_spec())
    p.on_activation("a", 1, 1.0, 0.0)
    acts = p.poll(1.1)
    assert [e.levels for e in acts if isinstance(e, Evaluate)] == [{"a": 1.0, "b": 0.0}]
    logs = [a for a in acts if isinstance(a, Log)]
    for tick in range(2, 20):                       # each tick settles at once, silently
        acts = p.on_activation("a", tick, 1.0, 1.1)
        assert [e.tick for e in acts if isinstance(e, Evaluate)] == [tick]
        logs += [a for a in acts if isinstance(a, Log)]
    assert len(logs) == 1 and "source b silent" in logs[0].message
    # b comes back (even a stale report shows it is alive): waited for again.
    acts = p.on_activation("b", 5, 1.0, 2.0)
    assert any("reports again" in a.message for a in acts if isinstance(a, Log))
    assert not [e for e in p.on_activation("a", 20, 1.0, 2.0) if isinstance(e, Evaluate)]
    assert [e.levels for e in p.on_activation("b", 20, 0.0, 2.0) if isinstance(e, Evaluate)] == [{"a": 1.0, "b": 0.0}]


def test_known_mute_provider_is_asked_but_not_waited_for():
    p = TickProtocol(_spec(sources={"a": 1.0}, providers={"m": "memory_previous"}))
    acts = p.on_activation("a", 1, 1.0, 0.0)
    assert [r.providers for r in acts if isinstance(r, Request)] == [("m",)]
    acts = p.poll(0.6)
    assert [e.percepts for e in acts if isinstance(e, Evaluate)] == [{"m": None}]
    acts = p.on_activation("a", 2, 1.0, 0.7)                      # still asked, settled at once
    assert [r.providers for r in acts if isinstance(r, Request)] == [("m",)]
    assert [e.tick for e in acts if isinstance(e, Evaluate)] == [2] and p.muted("m")
    from schema_nodes.codec import Percept
    p.on_percept("m", 1, Percept(1, "m", True, {"x": 1}, (0, None)), 0.8)   # late answer: alive again
    assert not p.muted("m")
    assert not [e for e in p.on_activation("a", 3, 1.0, 0.9) if isinstance(e, Evaluate)]


# ------------------------------------------------------------------ announced deaths

def test_a_gone_source_counts_as_not_firing_from_its_tick_at_once_and_is_not_degraded():
    p = TickProtocol(_spec(providers={"b": PRECEDING}, suppressors=("d",)))
    for tick in (1, 2):
        p.on_activation("a", tick, 1.0, 0.0)
    acts = p.gone("b", 1, 0.0)                       # died before tick 1; d has not reported yet
    assert not [e for e in acts if isinstance(e, Evaluate)]
    acts = p.on_suppression("d", 1, False, (), 0.0) + p.on_suppression("d", 2, False, (), 0.0)
    evs = [e for e in acts if isinstance(e, Evaluate)]
    assert [(e.tick, e.levels, e.percepts) for e in evs] == [(1, {"a": 1.0, "b": 0.0}, {"b": None}),
                                                             (2, {"a": 1.0, "b": 0.0}, {"b": None})]
    assert not [a for a in p.poll(1e6) if not isinstance(a, Log)]        # nothing timed out


def test_a_source_gone_later_is_waited_for_before_its_tick():
    p = TickProtocol(_spec())
    p.on_activation("a", 1, 1.0, 0.0)
    assert not [e for e in p.gone("b", 2, 0.0) if isinstance(e, Evaluate)]   # tick 1 still needs b
    acts = p.on_activation("b", 1, 1.0, 0.0)
    assert [e.levels for e in acts if isinstance(e, Evaluate)] == [{"a": 1.0, "b": 1.0}]
    acts = p.on_activation("a", 2, 1.0, 0.0)
    assert [e.levels for e in acts if isinstance(e, Evaluate)] == [{"a": 1.0, "b": 0.0}]
    p.reset(10)                                       # a new trial starts healthy: b waited for again
    assert not [e for e in p.on_activation("a", 10, 1.0, 0.0) if isinstance(e, Evaluate)]


# ------------------------------------------------------------------ nodes that left the ROS graph

def test_a_source_that_left_the_graph_is_gone_from_the_first_tick_it_did_not_report_and_degraded():
    from schema_nodes.tick import Degraded
    p = TickProtocol(_spec(providers={"b": PRECEDING}))
    p.reset(1)
    assert not [e for e in p.on_activation("a", 1, 1.0, 0.0) if isinstance(e, Evaluate)]
    p.on_activation("b", 1, 1.0, 0.0)                 # b reported tick 1 (its percept is asked)
    p.on_activation("a", 2, 1.0, 0.0)
    acts = p.left("b", 0.0)                          # ... then left, its answer for 1 never came
    assert [(d.tick, "b left the ROS graph" in d.reason) for d in acts if isinstance(d, Degraded)] == [(1, True)]
    evs = [e for e in acts if isinstance(e, Evaluate)]
    assert [(e.tick, e.levels, e.percepts) for e in evs] == [(1, {"a": 1.0, "b": 1.0}, {"b": None}),
                                                             (2, {"a": 1.0, "b": 0.0}, {"b": None})]
    assert p.left("b", 0.0) == []                    # reported once
    assert not [a for a in p.poll(1e6) if not isinstance(a, Log)]


def test_a_source_that_left_after_reporting_is_gone_from_its_next_tick():
    from schema_nodes.tick import Degraded
    p = TickProtocol(_spec())
    p.reset(1)
    p.on_activation("b", 1, 0.5, 0.0)
    p.on_activation("b", 2, 0.5, 0.0)                # b reported 1 and 2, a only 1 so far
    p.on_activation("a", 1, 1.0, 0.0)
    assert [d.tick for d in p.left("b", 0.0) if isinstance(d, Degraded)] == [3]
    assert [e.levels for e in p.on_activation("a", 2, 1.0, 0.0) if isinstance(e, Evaluate)] == [{"a": 1.0, "b": 0.5}]
    assert [e.levels for e in p.on_activation("a", 3, 1.0, 0.0) if isinstance(e, Evaluate)] == [{"a": 1.0, "b": 0.0}]
    assert TickProtocol(_spec()).left("b", 0.0) == []   # before any trial: nothing is due


def test_ticks_whose_every_source_is_gone_are_settled_as_the_clock_starts_them():
    p = TickProtocol(_spec(sources={"a": 1.0}))
    p.reset(1)
    assert p.started(5, 0.0) == [] and not p.has_gone    # a live source: its reports open ticks
    assert [e.tick for e in p.on_activation("a", 1, 1.0, 0.0) if isinstance(e, Evaluate)] == [1]
    p.gone("a", 2, 0.0)                                  # no report of a will open tick 2 now
    assert p.has_gone
    evs = [e for e in p.started(4, 0.0) if isinstance(e, Evaluate)]
    assert [(e.tick, e.run, e.levels) for e in evs] == [(t, True, {"a": 0.0}) for t in (2, 3, 4)]  # threshold 0
    assert p.started(4, 0.0) == [] and p.last_done == 4  # nothing beyond the clock's tick
    p.reset(10)
    assert p.started(12, 0.0) == [] and p.last_done == 9  # a new trial starts healthy


def test_departure_watch_looks_only_at_a_due_tick_that_stands_still():
    from schema_nodes.departures import LOOK_AFTER, DepartureWatch
    w = DepartureWatch({"/r/b": "b", "/r/c": "c"})
    assert not w.due(None, 5, 0.0)                   # no trial
    assert not w.due(4, 4, 0.0)                      # tick 4 settled, 5 not started
    assert not w.due(4, 5, 0.0)                      # 5 started: the wait begins
    assert not w.due(4, 5, LOOK_AFTER / 2)
    assert w.due(4, 5, LOOK_AFTER)
    assert not w.due(5, 6, LOOK_AFTER + 0.1)         # progress: a new wait


def test_departure_watch_names_a_node_seen_before_and_missing_twice():
    from schema_nodes.departures import DepartureWatch
    w = DepartureWatch({"/r/b": "b", "/r/c": "c"})
    w.saw(["/r/b", "/r/x"])                          # c never seen (not yet discovered)
    assert w.look(["/r/x"]) == []                    # b missing once: its last reports may be queued
    assert w.look(["/r/b"]) == []                    # back: not gone
    assert w.look([]) == []
    assert w.look([]) == ["b"]                       # missing twice in a row; c was never seen
    assert not DepartureWatch({})                    # nothing remote to watch


def test_a_last_resort_timeout_reports_the_tick_as_degraded():
    from schema_nodes.tick import Degraded
    p = TickProtocol(_spec())
    p.on_activation("a", 1, 1.0, 0.0)
    assert not [a for a in p.poll(0.5) if isinstance(a, Degraded)]
    assert [(d.tick, "source b" in d.reason) for d in p.poll(1.1) if isinstance(d, Degraded)] == [(1, True)]


@pytest.mark.timeout(300)
def test_a_killed_node_gives_the_same_trajectory_in_single_and_per_node_hosting_undegraded():
    """kill:position_sense@2 (top foraging strategy, 8 s): announced on /sim/dead, handled at
    the same tick in both hosting modes; no timeout is involved, so the run is not degraded."""
    from experiment_harness.session import Session
    cfg = runconfig.load("foraging")
    results = {}
    for hosting in ("single", "per-node"):
        with Session("foraging", "approach_general_feeder_position", cfg, hosting=hosting, duration=8.0, seed=2,
                     faults=[faults.parse("kill:position_sense@2")]) as session:
            summary = session.run_trial(timeout=240)
        assert summary["faults"][0]["killed_at"][0]["tick"] == 32, summary["faults"]
        assert summary["degraded"] is False and summary["command_timeouts"] == 0, summary["degraded_by"]
        results[hosting] = summary["trajectory_sha256"]
    assert results["single"] == results["per-node"]
