"""Graph description as data and start-up validation: every refusal names the schemas involved."""
import pytest

from schema_nodes import Graph, GraphError
from schema_nodes.examples import AlwaysDrive, MoveForward, ObstacleSense, SideMemory, TurnAway, bench_graph, toy_graph
from schema_nodes.schemas import RangeRingSensor, WheelActuator


def base():
    """A valid two-layer graph to break in each test."""
    return toy_graph("r")


def refused(graph, *names):
    with pytest.raises(GraphError) as err:
        graph.validate()
    text = str(err.value)
    for name in names:
        assert name in text, f"{name!r} not named in: {text}"
    return text


def test_valid_graphs_pass_and_round_trip():
    for g in (toy_graph(), bench_graph()):
        g.validate()
        again = Graph.from_dict(g.to_dict()).validate()
        assert again.to_dict() == g.to_dict()
        assert again.schema_count() == g.schema_count()
    assert bench_graph().schema_count() == 20


def test_describe_names_layers_drives_and_owners(tmp_path):
    g = toy_graph()
    text = g.describe()
    assert "layer avoid_obstacles: drive avoid_drive, suppresses move_drive" in text
    assert "owns competence turn_away" in text and "shared: ir_sensor (sensor)" in text
    assert "move_forward <- side_memory [memory, previous tick]" in text
    path = g.draw(str(tmp_path / "g.png"))
    assert open(path, "rb").read(8) == b"\x89PNG\r\n\x1a\n"


def test_activation_cycle_refused():
    g = base()
    g.connect("turn_away", "avoid_drive")
    assert "activation cycle" in refused(g, "avoid_drive", "turn_away")


def test_request_to_non_preceding_non_memory_refused():
    g = base()
    g.request("obstacle_sense", "turn_away")          # turn_away comes after obstacle_sense
    assert "neither precedes" in refused(g, "obstacle_sense", "turn_away")
    g = base()
    g.request("move_forward", "obstacle_sense")       # a parallel branch: not an ancestor
    refused(g, "move_forward", "obstacle_sense")


def test_request_to_memory_anywhere_is_fine():
    g = base()
    g.request("turn_away", "side_memory")
    g.validate()


def test_suppression_cycle_refused():
    g = base()
    g.layers["wander"].suppresses.append("avoid_drive")
    assert "suppression cycle" in refused(g, "avoid_drive", "move_drive")


def test_drive_shared_by_two_layers_refused():
    g = base()
    g.layer("again", drive="avoid_drive")
    assert "shared by layers" in refused(g, "avoid_drive", "again", "avoid_obstacles")


def test_layer_without_exactly_one_drive_refused():
    g = base()
    g.layer("empty", drive=None)
    assert "no drive" in refused(g, "empty")
    g = base()
    g.layer("two", drive=AlwaysDrive("d1"), schemas=[AlwaysDrive("d2")])
    g.connect("ir_sensor", "d1")
    g.connect("ir_sensor", "d2")
    assert "more than one drive" in refused(g, "two", "d1", "d2")
    g = base()
    g.layer("bad", drive="obstacle_sense")
    refused(g, "bad", "obstacle_sense")


def test_drive_outside_any_layer_refused():
    g = base()
    g.add(AlwaysDrive("loose"))
    g.connect("ir_sensor", "loose")
    assert "no layer" in refused(g, "loose")


def test_unordered_drives_reaching_one_actuator_refused():
    g = base()
    g.layers["avoid_obstacles"].suppresses.clear()
    text = refused(g, "avoid_drive", "move_drive", "wheels")
    assert "neither suppresses the other" in text


def test_transitive_suppression_orders_drives():
    g = Graph("r")
    g.add(RangeRingSensor("ir"))
    g.add(WheelActuator("wheels"))
    for d, sup in (("a", ["b"]), ("b", ["c"]), ("c", [])):
        g.layer(f"layer_{d}", drive=AlwaysDrive(d, threshold=0), schemas=[MoveForward(f"{d}_move")], suppresses=sup)
        g.connect("ir", d)
        g.connect(d, f"{d}_move")
        g.connect(f"{d}_move", "wheels")
    g.validate()                                       # a and c ordered through b


@pytest.mark.parametrize("edge", ["connect", "request", "suppress", "own"])
def test_dangling_names_refused(edge):
    g = base()
    if edge == "connect":
        g.connect("obstacle_sense", "ghost")
    elif edge == "request":
        g.request("turn_away", "ghost")
    elif edge == "suppress":
        g.layers["wander"].suppresses.append("ghost")
    else:
        g.layers["wander"].schemas.append("ghost")
    refused(g, "ghost")


def test_non_sensor_without_activation_source_refused():
    g = base()
    g.add(ObstacleSense("orphan_sense"))
    assert "no activation source" in refused(g, "orphan_sense")


def test_sensor_with_activation_source_refused():
    g = base()
    g.add(RangeRingSensor("ir2"))
    g.connect("obstacle_sense", "ir2")
    refused(g, "ir2", "obstacle_sense")


def test_duplicate_names_refused():
    g = base()
    with pytest.raises(GraphError, match="obstacle_sense"):
        g.add(ObstacleSense("obstacle_sense"))
    with pytest.raises(ValueError):
        TurnAway("bad name")


def test_all_problems_reported_at_once():
    g = base()
    g.add(SideMemory("m2"))
    g.add(ObstacleSense("s2"))
    with pytest.raises(GraphError) as err:
        g.validate()
    assert len(err.value.problems) == 2 and "m2" in str(err.value) and "s2" in str(err.value)
