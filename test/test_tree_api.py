"""The public tree API from a user's file: loading by path, building on a registered tree,
and mistakes reported with the user's file and line (no traceback)."""
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from experiment_harness import runconfig
from strategy_trees import Layer, SchemaSpec, Strategy, StrategyTree, TreeError, load_tree
from strategy_trees.registry import UnknownTree, available_trees
from paper_trees import foraging

ROOT = Path(__file__).resolve().parents[1]

# A new layer on top of the foraging tree's root: with low energy and nothing else to do,
# spin toward the brightest pixel. Line numbers below refer to this text.
GOOD = '''\
from schema_nodes import Drive, Sense
from strategy_trees import Layer, SchemaSpec, Strategy, StrategyTree
from paper_trees import foraging

FORAGING_DRIVES = sorted(foraging.TREE.drives())

class BrightSense(Sense):
    """Fires with the bearing of the brightest column of the camera image."""

    def evaluate(self, ctx):
        image = ctx.percept("camera_sensor")
        return None if image is None else {"bearing": 0.0}


class SpinDrive(Drive):
    def evaluate(self, ctx):
        return {"bearing": ctx.percept("bright_sense")["bearing"], "speed": 0.05}


SPIN = Layer("spin", drive="spin_drive", drive_class=SpinDrive,
             sources=[("bright_sense", 1.0)], competences=["approach_object"],
             inhibits=FORAGING_DRIVES, owns=["bright_sense"])

TREE = StrategyTree(
    name="spinning", problem="spin", metric="feeding_rate", unit="feedings per {duration} s",
    strategies=[Strategy("spin_toward_light", "spin toward the light", skills=["spin"], layers=[SPIN])],
    schemas=[SchemaSpec("bright_sense", BrightSense, sources=[("camera_sensor", 1.0)],
                        reads=["camera_sensor"])],
    built_on=foraging.TREE, base_strategy="approach_general_feeder_position",
)
'''
LAYER_LINE = GOOD.splitlines().index('SPIN = Layer("spin", drive="spin_drive", drive_class=SpinDrive,') + 1
SCHEMA_LINE = GOOD.splitlines().index('    schemas=[SchemaSpec("bright_sense", BrightSense, sources=[("camera_sensor", 1.0)],') + 1


def write(tmp_path, text, name="user_tree"):
    # A fresh module name per test: a loaded file stays imported under its name.
    path = tmp_path / f"{name}_{abs(hash(str(tmp_path))) % 10**8}.py"
    path.write_text(textwrap.dedent(text))
    return str(path)


def test_a_user_file_builds_a_layer_on_a_registered_tree(tmp_path):
    path = write(tmp_path, GOOD)
    tree = load_tree(path)
    assert tree.name == "spinning" and tree.robots == 1
    layers = [layer.name for layer in tree.controller_layers("spin_toward_light")]
    assert layers[:4] == ["move", "avoid_obstacles", "approach_full_feeders", "touch_full_feeders"]
    assert layers[-1] == "spin"
    cfg = runconfig.load(path)  # the foraging parameters apply to the layers below
    assert "move" in cfg["params"]
    (graph,) = tree.build_graphs("spin_toward_light", cfg)
    assert graph.owner("bright_sense") == "spin"
    assert set(graph.suppresses("spin_drive")) == set(foraging.TREE.drives())
    # The folder is on PYTHONPATH for child processes (per-node hosting, evaluation workers).
    assert str(tmp_path) in os.environ["PYTHONPATH"].split(os.pathsep)


def test_unknown_schema_names_the_layer_line(tmp_path):
    path = write(tmp_path, GOOD.replace('competences=["approach_object"]', 'competences=["approach_objekt"]'))
    with pytest.raises(TreeError) as err:
        load_tree(path)
    assert str(err.value).startswith(f"{path}:{LAYER_LINE}: spinning tree: layer spin: unknown schema 'approach_objekt'")


def test_unknown_inhibited_drive_names_the_layer_line(tmp_path):
    path = write(tmp_path, GOOD.replace('inhibits=FORAGING_DRIVES', 'inhibits=FORAGING_DRIVES + ["mover_drive"]'))
    with pytest.raises(TreeError, match=rf"^{path}:{LAYER_LINE}: .*inhibits unknown drive 'mover_drive'"):
        load_tree(path)


def test_unknown_schema_in_a_schema_declaration_names_its_line(tmp_path):
    path = write(tmp_path, GOOD.replace('reads=["camera_sensor"])]', 'reads=["camera"])]'))
    with pytest.raises(TreeError, match=rf"^{path}:{SCHEMA_LINE}: .*schema bright_sense: unknown schema 'camera'"):
        load_tree(path)


def test_two_drives_on_the_wheels_without_an_inhibition_name_both_declarations(tmp_path):
    # Inhibiting neither touching nor avoiding (not even through another drive), spin and
    # obstacle avoidance can both command the wheels.
    path = write(tmp_path, GOOD.replace(
        'inhibits=FORAGING_DRIVES',
        'inhibits=[d for d in FORAGING_DRIVES if d not in ("touch_full_feeders_drive", "avoid_obstacles_drive")]'))
    tree = load_tree(path)  # structurally fine: the graph shows the problem
    cfg = runconfig.load(path)
    with pytest.raises(TreeError) as err:
        tree.build_graphs("spin_toward_light", cfg)
    message = str(err.value)
    assert "drives 'avoid_obstacles_drive' and 'spin_drive' can both be active" in message
    assert f"{path}:{LAYER_LINE}" in message
    assert "paper_trees/foraging.py" in message  # the other drive's declaration


def test_activation_cycle_names_the_declarations(tmp_path):
    cyclic = GOOD.replace('sources=[("camera_sensor", 1.0)],\n                        reads=["camera_sensor"])]',
                          'sources=[("camera_sensor", 1.0), ("spin_drive", 1.0)],\n'
                          '                        reads=["camera_sensor"])]')
    assert cyclic != GOOD
    path = write(tmp_path, cyclic)
    tree = load_tree(path)
    with pytest.raises(TreeError) as err:
        tree.build_graphs("spin_toward_light", runconfig.load(path))
    assert "cycle" in str(err.value) and f"{path}:{SCHEMA_LINE}" in str(err.value)


def test_errors_while_importing_a_user_file_name_its_line(tmp_path):
    path = write(tmp_path, GOOD.replace("class SpinDrive(Drive):", "class SpinDrive(Driv):"))
    line = GOOD.splitlines().index("class SpinDrive(Drive):") + 1
    with pytest.raises(TreeError, match=rf"^{path}:{line}: NameError: name 'Driv' is not defined"):
        load_tree(path)
    bad_syntax = write(tmp_path, GOOD.replace("def evaluate(self, ctx):\n        image", "def evaluate(self, ctx)\n        image"),
                       name="syntax")
    with pytest.raises(TreeError, match=r":10: syntax error"):
        load_tree(bad_syntax)


def test_files_without_a_tree_and_unknown_names_are_refused(tmp_path):
    path = write(tmp_path, "X = 1\n")
    with pytest.raises(TreeError, match="TREE must be a strategy_trees.StrategyTree, got NoneType"):
        load_tree(path)
    with pytest.raises(UnknownTree, match="no such tree file"):
        load_tree(str(tmp_path / "missing.py"))
    with pytest.raises(UnknownTree, match="valid trees: foraging, conflict"):
        load_tree("forage")
    assert {"foraging", "conflict"} <= set(available_trees())


def test_declarations_refuse_malformed_fields_at_their_line():
    with pytest.raises(TypeError, match=r"test_tree_api.py:\d+: layer x: sources: expected \(schema name, weight\)"):
        Layer("x", drive="x_drive", drive_class=object, sources=[("a", "heavy")])
    with pytest.raises(TreeError, match="unknown metric 'speed'"):
        StrategyTree("t", "p", "speed", "u", strategies=[Strategy("s", "d")])
    with pytest.raises(TreeError, match="built_on and base_strategy go together"):
        StrategyTree("t", "p", "feeding_rate", "u", strategies=[Strategy("s", "d")], built_on=None,
                     base_strategy="x")
    with pytest.raises(TreeError, match="schemas must be SchemaSpec"):
        StrategyTree("t", "p", "feeding_rate", "u", strategies=[Strategy("s", "d")],
                     schemas={"a": SchemaSpec("b", object)})


def test_tree_script_reports_a_broken_user_file_without_a_traceback(tmp_path):
    path = write(tmp_path, GOOD.replace('competences=["approach_object"]', 'competences=["approach_objekt"]'))
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "tree.py"), path],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert f"{path}:{LAYER_LINE}" in out.stderr and "Traceback" not in out.stderr
    good = write(tmp_path, GOOD, name="good")
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "tree.py"), good, "--graph", "spin_toward_light"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "layer spin: drive spin_drive; own schemas bright_sense; inhibits approach_full_feeders_drive" in out.stdout
    assert "spin_drive <- bright_sense" in out.stdout
