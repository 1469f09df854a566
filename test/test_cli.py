"""User mistakes on the command line get one clear line and exit 2, never a traceback."""
import os
import subprocess
import sys

import pytest

from experiment_harness.runconfig import default_path as runconfig_default

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def script(name, *args):
    return subprocess.run([sys.executable, os.path.join(REPO, "scripts", name), *args], capture_output=True,
                          text=True, timeout=120, cwd=REPO)


def test_help_lists_every_strategy():
    out = script("bringup.py", "--help")
    assert out.returncode == 0
    for name in ("random_wandering", "approach_general_feeder_position", "uncritical_fighting",
                 "stylized_hierarchy_formation"):
        assert name in out.stdout


@pytest.mark.parametrize("args, message", [
    (["foraging", "--strategy", "wander"], "valid strategies: random_wandering"),
    (["foraging", "--rate", "fast"], "--rate"),
    (["foraging", "--duration", "-3"], "positive number of seconds"),
    (["nope"], "unknown strategy tree 'nope'; valid trees: foraging, conflict"),
    (["foraging", "--fault", "kill:nothing@3"], "unknown schema 'nothing'"),
])
def test_bringup_refuses_bad_options(args, message):
    out = script("bringup.py", *args)
    assert out.returncode == 2, out.stderr
    assert message in out.stderr and "Traceback" not in out.stderr


def test_a_malformed_world_file_is_refused_naming_file_and_field(tmp_path):
    world = open(runconfig_default("world.yaml")).read().replace("radius: 0.03", "radius: -0.03")
    path = tmp_path / "bad_world.yaml"
    path.write_text(world)
    out = script("bringup.py", "foraging", "--world", str(path))
    assert out.returncode == 2
    assert "bad_world.yaml" in out.stderr and "feeder.radius" in out.stderr and "Traceback" not in out.stderr
    out = script("evaluate.py", "foraging", "--world", str(path), "--trials", "1")
    assert out.returncode == 2 and "feeder.radius" in out.stderr


def test_evaluate_refuses_bad_counts():
    out = script("evaluate.py", "foraging", "--trials", "0")
    assert out.returncode == 2 and "at least 1" in out.stderr
    out = script("evaluate.py", "foraging", "--strategies", "random_wandering,flying")
    assert out.returncode == 2 and "valid strategies" in out.stderr
