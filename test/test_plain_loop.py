"""The plain loop (schema_nodes.plain, experiment_harness.floor): the schemas settled with no
ROS at all give the same trajectory as single hosting for the same seed (the design is
deterministic: no answer depends on message timing), for the top foraging and the top
conflict strategy; and it refuses what it cannot settle."""
import pytest

from experiment_harness import runconfig
from experiment_harness.floor import PlainTrial
from schema_nodes.graph import Graph
from schema_nodes.plain import PlainGraph
from schema_nodes.schema import Competence, Drive
from schema_nodes.schemas import RangeRingSensor, WheelActuator

pytestmark = pytest.mark.timeout(600)
STRATEGIES = {"foraging": "approach_general_feeder_position", "conflict": "stylized_hierarchy_formation"}
SEED = 3
DURATION = 6.0


def _single_hosting(tree: str, cfg: dict) -> dict:
    from experiment_harness.session import Session
    session = Session(tree, STRATEGIES[tree], cfg, duration=DURATION, seed=SEED)
    try:
        return session.run_trial()
    finally:
        session.close()


@pytest.mark.parametrize("tree", sorted(STRATEGIES))
def test_plain_loop_has_single_hostings_trajectory(tree):
    cfg = runconfig.load(tree)
    trial = PlainTrial(tree, STRATEGIES[tree], cfg, duration=DURATION, seed=SEED)
    plain = trial.run()
    hosted = _single_hosting(tree, cfg)
    assert hosted["degraded"] is False and hosted["command_timeouts"] == 0
    assert plain["sim_time"] == pytest.approx(hosted["sim_time"])
    assert plain["trajectory_sha256"] == hosted["trajectory_sha256"]
    # evaluate.py --hosting plain reports it as a Session would: every field alike but how
    # it ran (survival time and censoring too, for the conflict tree)
    summary = trial.summary()
    ran = {"hosting", "wall_time", "rtf"}
    assert summary["hosting"] == "plain" and set(summary) == set(hosted)
    assert {k: v for k, v in summary.items() if k not in ran} == {k: v for k, v in hosted.items() if k not in ran}
    # Another seed is another trajectory: the hash compares something.
    other = PlainTrial(tree, STRATEGIES[tree], cfg, duration=DURATION, seed=SEED + 1).run()
    assert other["trajectory_sha256"] != plain["trajectory_sha256"]


def _toy_graph(robot: str = "khepera1", **sensor) -> Graph:
    g = Graph(robot)
    g.add(RangeRingSensor("ir_sensor", **sensor))
    g.add(Drive("move_drive", threshold=1.0))
    g.add(Competence("go"))
    g.add(WheelActuator("wheels"))
    g.connect("ir_sensor", "move_drive")
    g.connect("move_drive", "go")
    g.connect("go", "wheels")
    g.layer("move", drive="move_drive", schemas=["go"])
    return g


def test_plain_graph_settles_sources_first_and_waits_for_every_input():
    graph = PlainGraph(_toy_graph())
    assert graph.order == ["ir_sensor", "move_drive", "go", "wheels"]
    assert graph.input_topics() == {f"/khepera1/ir_{i}" for i in range(6)}
    # An incomplete tick: the sensor does not fire, nothing downstream runs, the wheels stop.
    out = graph.step(0, {})
    cmd = out["/khepera1/cmd_vel"]
    assert (cmd.twist.linear.x, cmd.twist.angular.z) == (0.0, 0.0)
    assert graph._cores["ir_sensor"].fired is False and graph._cores["move_drive"].fired is False


def test_floor_refuses_a_sensor_topic_the_simulator_does_not_publish(monkeypatch):
    cfg = runconfig.load("foraging")
    real = runconfig.build_graphs

    def renamed(tree, strategy, cfg):
        graphs = real(tree, strategy, cfg)
        return [_toy_graph(graphs[0].robot, params={"topic": "sonar_{i}"})]
    monkeypatch.setattr(runconfig, "build_graphs", renamed)
    with pytest.raises(ValueError, match="sonar_0"):
        PlainTrial("foraging", STRATEGIES["foraging"], cfg, duration=1.0, seed=0)
