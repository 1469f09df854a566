"""The numba kernels' on-disk cache: never committed, and a read-only install without any
writable cache directory still works (the kernels are compiled in memory, with a warning)."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

_PROBE = """
import warnings
warnings.simplefilter("always")
from khepera_sim import raycast
from khepera_sim.world import World
from paper_trees import vision
readings = World(robots=2, seed=1).sense()
assert all(r.image.shape[1] == 120 for r in readings.values())
assert vision._classify_kernel() is not None
print("in memory:", len(raycast._IN_MEMORY))
"""


def test_no_numba_cache_file_is_tracked():
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert not [p for p in tracked.splitlines() if p.endswith((".nbi", ".nbc")) or "__pycache__" in p]


def test_a_read_only_install_without_a_cache_directory_compiles_in_memory(tmp_path):
    # A read-only bind mount of a copy of the sources and of HOME, in a mount namespace of
    # its own (root only: a plain chmod does not stop root from writing).
    if os.geteuid() != 0 or shutil.which("unshare") is None or shutil.which("mount") is None:
        pytest.skip("needs root and unshare(1) for a read-only mount")
    src, home = tmp_path / "src", tmp_path / "home"
    home.mkdir()
    for package in ("khepera_sim", "paper_trees", "schema_nodes"):
        shutil.copytree(ROOT / "src" / package, src / package, ignore=shutil.ignore_patterns("__pycache__"))
    probe = tmp_path / "probe.py"
    probe.write_text(_PROBE)
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(PYTHONPATH=str(src), HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"))
    script = (f"mount --bind {src} {src} && mount -o remount,bind,ro {src} && "
              f"mount --bind {home} {home} && mount -o remount,bind,ro {home} && "
              f"exec {sys.executable} {probe}")
    if subprocess.run(["unshare", "-m", "true"], capture_output=True).returncode != 0:
        pytest.skip("unshare -m is not permitted here")
    out = subprocess.run(["unshare", "-m", "sh", "-c", script], env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "in memory: 8" in out.stdout
    assert "numba cannot cache" in out.stderr
    assert not list(src.rglob("*.nbi"))
