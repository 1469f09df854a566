"""A schema node warms its schema up before its first ack (Schema.warm_up), and the paper's
camera senses load every compiled kernel then, so a trial's first tick loads nothing.

Why it matters: loading the camera kernels costs a few seconds of CPU per process; in
per-layer or per-node hosting every child paid it on tick 0, and with both cores loaded
many times over a child stayed silent on tick 0 past its receivers' 30 s last-resort
timeout (seen in test_determinism at load 40-54: "source ... silent (>30 s)", degraded).
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from schema_nodes.examples import ObstacleSense, toy_graph
from schema_nodes.hosting import Host

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.timeout(300)

WARMED = []


class WarmObstacleSense(ObstacleSense):
    """The toy's obstacle sense, noting when it is warmed up."""

    def warm_up(self):
        WARMED.append(self.name)


def test_a_schema_node_warms_its_schema_up_when_it_is_made():
    graph = toy_graph()
    graph.schemas["obstacle_sense"] = WarmObstacleSense("obstacle_sense", params={"near": 0.03})
    WARMED.clear()
    with Host(graph, mode="single"):
        assert WARMED == ["obstacle_sense"]     # made, not spun: before it could ack a trial
    assert WARMED == ["obstacle_sense"]


# In a fresh process: warm every schema of a tree up, then count what numba compiles or
# loads while the schemas see real camera images (a plain-loop trial).
_SCRIPT = r"""
import sys
import numba
from experiment_harness import runconfig
from experiment_harness.floor import PlainTrial

tree, strategy = sys.argv[1], sys.argv[2]
trial = PlainTrial(tree, strategy, runconfig.load(tree), duration=3.0, seed=1)
for graph in trial.graphs.values():
    for schema in graph.graph.schemas.values():
        schema.warm_up()
made, njit = [], numba.njit

def counting(*args, **kw):
    deco = njit(*args, **kw)
    def wrap(func):
        made.append(f"{func.__module__}.{func.__name__}")
        return deco(func)
    return wrap

numba.njit = counting
trial.run()
print("after warm-up:", [m for m in made if m.startswith("paper_trees")])
"""


@pytest.mark.parametrize("tree,strategy", [("foraging", "approach_general_feeder_position"),
                                           ("conflict", "stylized_hierarchy_formation")])
def test_after_warm_up_the_first_images_load_no_kernel(tree, strategy):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    out = subprocess.run([sys.executable, "-c", _SCRIPT, tree, strategy], capture_output=True, text=True,
                         timeout=240, env=env, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "after warm-up: []", out.stdout
