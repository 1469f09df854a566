"""A schema host process always leaves once told to or once its parent is gone, even when
its teardown hangs in the middleware (orphaned children of an interrupted run were found
alive an hour later, ignoring SIGTERM): `schema_nodes.host.TEARDOWN_LIMIT`."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from processes import alive
from schema_nodes.examples import toy_graph

pytestmark = pytest.mark.timeout(300)

# The host with a teardown that never ends (its executor's remove_node sleeps an hour) and a
# limit of 2 s instead of 20 s.
STUCK_HOST = """
import sys, time
from schema_nodes import host
host.TEARDOWN_LIMIT = 2
make = host.default_executor

class StuckTeardown:
    def __init__(self, real):
        self.real = real
    def add_node(self, node):               # after main() installed its signal handlers
        self.real.add_node(node)
        print("hosting", flush=True)
    def spin_once(self, timeout_sec=None):
        self.real.spin_once(timeout_sec=timeout_sec)
    def remove_node(self, node):
        time.sleep(3600)
    def shutdown(self):
        self.real.shutdown()

host.default_executor = lambda context: StuckTeardown(make(context))
sys.exit(host.main(sys.argv[1:]))
"""


def _start(tmp_path, argv_prefix):
    path = tmp_path / "toy.json"
    path.write_text(json.dumps(toy_graph().to_dict()))
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return subprocess.Popen([*argv_prefix, "--graph", str(path), "--only", "toy/obstacle_sense"],
                            env=env, stdout=subprocess.PIPE, text=True, start_new_session=True)


def _wait_gone(proc, within: float):
    try:
        return proc.wait(within)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(30)
        raise AssertionError("the host was still alive") from None


def test_a_host_whose_teardown_hangs_still_ends_after_sigterm(tmp_path):
    proc = _start(tmp_path, [sys.executable, "-c", STUCK_HOST])
    assert proc.stdout.readline() == "hosting\n"
    os.killpg(proc.pid, signal.SIGTERM)
    # SIGALRM's default action ends it 2 s after the signal; a hang guard of 60 s.
    assert _wait_gone(proc, 60) == -signal.SIGALRM


def test_a_second_sigterm_ends_a_host_at_once(tmp_path):
    proc = _start(tmp_path, [sys.executable, "-c", STUCK_HOST.replace("TEARDOWN_LIMIT = 2", "TEARDOWN_LIMIT = 3600")])
    assert proc.stdout.readline() == "hosting\n"
    os.killpg(proc.pid, signal.SIGTERM)
    time.sleep(1.0)                        # the first one handled or not: the second ends it
    os.killpg(proc.pid, signal.SIGTERM)
    assert _wait_gone(proc, 60) == -signal.SIGTERM


# The host with a main thread stuck for an hour in its first spin (no Python signal handler
# would run there, as in a middleware call that never returns), started by a parent that
# then exits without stopping it.
STUCK_SPIN = STUCK_HOST.replace("self.real.spin_once(timeout_sec=timeout_sec)", "time.sleep(3600)")
ORPHANING_PARENT = """
import subprocess, sys
child = subprocess.Popen([sys.executable, "-c", sys.argv[1], *sys.argv[2:]], stdout=subprocess.PIPE, text=True)
assert child.stdout.readline() == "hosting\\n"
print(child.pid, flush=True)
"""


def test_an_orphaned_host_stuck_in_its_loop_ends_within_the_limit(tmp_path):
    parent = _start(tmp_path, [sys.executable, "-c", ORPHANING_PARENT, STUCK_SPIN])
    pid = int(parent.stdout.readline())
    try:
        assert parent.wait(60) == 0
        deadline = time.monotonic() + 60        # a hang guard: it goes about 3 s after its parent
        while alive(pid) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not alive(pid), "the orphaned host was still alive"
    finally:
        if alive(pid):                         # whatever failed, nothing is left behind
            os.kill(pid, signal.SIGKILL)
