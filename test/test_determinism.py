"""Determinism without wall clocks: the same seed gives the same trajectory in every hosting
mode and at any speed, while two busy loops load both cores (a healthy run never lets a
wall-clock timeout decide anything; a run that needed one says so: "degraded").

The top foraging strategy runs SIM_S simulated seconds at --rate max in single, per-layer
and per-node hosting, and at --rate 1.0 in the most distributed mode (per-node), all
against single hosting at --rate max; the top conflict strategy the same in single and
per-layer hosting. Shorter than the issue's 60 s, without per-node conflict (two robots:
some 50 processes) and without the rate-1.0 run of per-layer foraging (per-node has every
edge that per-layer has across processes): the suite must stay within 10 minutes on 2
cores, and per-node hosting runs near real time with both cores busy.
"""
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# One worker runs both trees (pytest-xdist --dist loadgroup): one pair of busy loops, not one per worker.
pytestmark = [pytest.mark.timeout(900), pytest.mark.xdist_group("busy_cores")]
STRATEGIES = {"foraging": "approach_general_feeder_position", "conflict": "stylized_hierarchy_formation"}
HOSTING = {"foraging": ("single", "per-layer", "per-node"), "conflict": ("single", "per-layer")}
SEED = 4
SIM_S = 6.0           # simulated seconds per run (at --rate 1.0 as many wall seconds)


@pytest.fixture(scope="module")
def busy_cores():
    """Two busy loops (one per core), stopped by their PIDs."""
    loops = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    yield [p.pid for p in loops]
    for proc in loops:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()


def run(tmp_path, tree, hosting, rate, duration):
    out = tmp_path / f"{tree}-{hosting}-{rate}-{duration:g}.json"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "bringup.py"), tree, "--strategy", STRATEGIES[tree],
                           "--seed", str(SEED), "--hosting", hosting, "--rate", rate, "--duration", f"{duration:g}",
                           "--quiet", "--summary", str(out)], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads(out.read_text())
    # The children's log lines (a slow ack says what it waits for) come with a failure.
    assert summary["degraded"] is False, (summary["degraded_by"], proc.stderr[-6000:])
    assert summary["command_timeouts"] == 0, proc.stderr[-6000:]
    return summary


@pytest.mark.parametrize("tree", sorted(STRATEGIES))
def test_same_trajectory_in_every_hosting_mode_at_any_rate_under_load(tmp_path, busy_cores, tree):
    at_max = {h: run(tmp_path, tree, h, "max", SIM_S) for h in HOSTING[tree]}
    digests = {h: s["trajectory_sha256"] for h, s in at_max.items()}
    assert len(set(digests.values())) == 1, digests
    assert at_max["single"]["sim_time"] > SIM_S - 1.0     # the run did what it was asked
    distributed = HOSTING[tree][-1]
    at_rate1 = run(tmp_path, tree, distributed, "1.0", SIM_S)
    assert at_rate1["trajectory_sha256"] == digests["single"], distributed
