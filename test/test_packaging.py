"""`pip install .` (not editable) into a fresh venv: console commands, `python -m` entry
points, the default configuration found through importlib.resources, trees found through
entry points (the paper's and a plug-in's)."""
import os
import subprocess
import sys
import sysconfig
import textwrap
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Building and installing into a fresh venv takes a while on a busy machine (build isolation
# fetches setuptools); the module fixture is counted in the first test.
# One pytest-xdist worker runs this module (--dist loadgroup): its module fixture is made once.
pytestmark = [pytest.mark.timeout(900), pytest.mark.xdist_group('installed_package')]

PLUGIN_TREE = '''\
from strategy_trees import Layer, Strategy, StrategyTree
from paper_trees import foraging
from paper_trees.foraging import MoveDrive

CREEP = Layer("creep", drive="creep_drive", drive_class=MoveDrive, params="move",
              sources=[("energy_sensor", 1.0)], competences=["move_forward"],
              inhibits=sorted(foraging.TREE.drives()))
TREE = StrategyTree(name="creeping", problem="creep", metric="feeding_rate", unit="feedings",
                    strategies=[Strategy("creep", "creep forward", layers=[CREEP])],
                    built_on=foraging.TREE, base_strategy="random_wandering")
'''


def run(cmd, cwd, env, timeout=300):
    out = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, f"{cmd}:\n{out.stdout}\n{out.stderr}"
    return out.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A fresh venv with this project installed from a copy of the checkout (pip install .,
    non-editable). The dependencies come from the test venv's site-packages (a .pth file),
    so pip resolves them as installed instead of downloading them again."""
    base = tmp_path_factory.mktemp("pkg")
    env_dir = base / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    site = Path(run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                    base, os.environ).strip())
    (site / "zz_test_venv_deps.pth").write_text(
        "import site; site.addsitedir(%r)\n" % sysconfig.get_paths()["purelib"])
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PATH"] = f"{env_dir / 'bin'}{os.pathsep}{env['PATH']}"
    # A copy of the sources without caches, built out of tree.
    src = base / "checkout"
    files = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-co", "--exclude-standard", "-z"],
                           capture_output=True, check=True).stdout.decode().split("\0")
    for rel in filter(None, files):
        if (ROOT / rel).is_file():
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            (src / rel).write_bytes((ROOT / rel).read_bytes())
    run([str(py), "-m", "pip", "install", "-q", "--no-input", str(src)], base, env, timeout=600)
    plugin = base / "plugin"
    (plugin / "creeping_tree").mkdir(parents=True)
    (plugin / "creeping_tree" / "__init__.py").write_text(PLUGIN_TREE)
    (plugin / "pyproject.toml").write_text(textwrap.dedent('''\
        [build-system]
        requires = ["setuptools>=68"]
        build-backend = "setuptools.build_meta"
        [project]
        name = "creeping-tree"
        version = "0.1"
        [project.entry-points."khepera_schemas.trees"]
        creeping = "creeping_tree:TREE"
        '''))
    run([str(py), "-m", "pip", "install", "-q", "--no-input", "--no-deps", str(plugin)], base, env, timeout=600)
    workdir = base / "elsewhere"   # not the checkout: nothing may be found relative to it
    workdir.mkdir()
    return py, env, workdir


def test_the_installed_package_is_not_the_checkout(installed):
    py, env, cwd = installed
    where = run([str(py), "-c", "import paper_trees, khepera_sim; print(paper_trees.__file__, khepera_sim.__file__)"],
                cwd, env)
    assert str(ROOT) not in where and "site-packages" in where


def test_console_commands_find_trees_and_default_configuration(installed):
    py, env, cwd = installed
    out = run(["khepera-tree", "foraging"], cwd, env)
    assert "approach_general_feeder_position" in out
    out = run([str(py), "-m", "experiment_harness.commands.tree", "conflict", "--graph", "uncritical_fighting"],
              cwd, env)
    assert "fight_drive <- khepera_sense" in out
    out = run(["khepera-bringup", "--help"], cwd, env)
    assert "creeping" in out and "foraging" in out      # trees through entry points


def test_a_plugin_tree_runs_by_name(installed):
    py, env, cwd = installed
    out = run(["khepera-tree", "creeping"], cwd, env)
    assert "layer creep: drive creep_drive" in out
    # The next domain of this module's block (test/conftest.py): no other module uses it.
    env = dict(env, ROS_DOMAIN_ID=str(int(os.environ["ROS_DOMAIN_ID"]) + 1))
    summary = cwd / "run.json"
    run(["khepera-bringup", "creeping", "--rate", "max", "--duration", "2", "--quiet", "--summary", str(summary)],
        cwd, env, timeout=600)       # a hang guard: its start-up took over 180 s at load 50
    import json
    data = json.loads(summary.read_text())
    assert data["tree"] == "creeping" and data["strategy"] == "creep" and data["sim_time"] >= 1.9
