"""Clean shutdown of bringup.py in per-node hosting: Ctrl-C, SIGTERM and a killed child stop
every process it started (a child that does not stop within the supervisor's grace period is
killed), leave no orphans, and set the exit status."""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from schema_nodes.hosting import Supervisor
from processes import alive

ROOT = Path(__file__).resolve().parents[1]


def start_bringup(domain: int):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.Popen([sys.executable, "-u", str(ROOT / "scripts" / "bringup.py"), "foraging",
                             "--strategy", "random_wandering", "--hosting", "per-node", "--rate", "1.0",
                             "--duration", "600", "--quiet"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    pids, lines = [], []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        m = re.match(r"bringup: child pids ([\d ]+)", line)
        if m:
            pids = [int(p) for p in m.group(1).split()]
        if line.startswith("bringup: foraging/"):     # the session is up
            break
    if not pids:  # never leave a half-started bringup behind
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail("bringup did not come up:\n" + "".join(lines))
    return proc, pids


# bringup's own teardown, then Supervisor.stop_all's grace and kill, with room for a loaded
# machine: a stop that takes longer is a hang.
STOP_BUDGET = 10.0 + Supervisor.GRACE + 2.0 + 20.0


def finish(proc, pids, timeout=STOP_BUDGET):
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        # The children hold our pipe too: kill them as well, or reading it never ends.
        os.killpg(proc.pid, signal.SIGKILL)
        for p in pids:
            if alive(p):
                os.kill(p, signal.SIGKILL)
        try:
            out, _ = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired as err:
            out = err.output or ""
        pytest.fail(f"bringup did not stop within {timeout:.0f} s:\n{out}")
    return out


def own_domain(offset: int) -> int:
    """A domain of this module's block (conftest gives each module a domain and the next three,
    so no other module, on either xdist worker, meets these runs)."""
    assert 0 <= offset <= 3
    return int(os.environ["ROS_DOMAIN_ID"]) + offset


@pytest.mark.parametrize("how, offset", [("SIGINT", 0), ("SIGTERM", 1), ("child", 2)])
def test_no_orphans_and_exit_status(how, offset):
    proc, pids = start_bringup(own_domain(offset))
    try:
        assert all(alive(p) for p in pids)
        time.sleep(1.0)
        if how == "child":
            os.kill(pids[len(pids) // 2], signal.SIGKILL)
        else:
            proc.send_signal(getattr(signal, how))
        out = finish(proc, pids)  # fails if stopping takes longer than its budget
        deadline = time.monotonic() + 5
        while any(alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [p for p in pids if alive(p)], out
        if how == "child":
            assert proc.returncode != 0, out
            assert "child" in out and "exited" in out, out
        else:
            assert proc.returncode == 0, out
            assert "trajectory sha256" in out, out            # the summary is printed
            assert "stopped by " + how in out, out
            # A signal is no error: nothing raised out of a node's callback (rclpy logs that FATAL).
            assert "FATAL" not in out and "Traceback" not in out, out
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        for p in pids:
            if alive(p):
                os.kill(p, signal.SIGKILL)
