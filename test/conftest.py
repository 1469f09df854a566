"""Shared test setup: every ROS process a test starts stays on this host, on a domain of its own."""
import itertools
import os

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# One domain per pytest process; parallel test runs on one machine do not see each other.
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))

# Compile (or load) the simulator's numba kernels once here, before any test starts a
# simulator process: on a fresh checkout the first compile takes seconds, and a process
# that pays it while a test waits for its first message would look hung. Later processes
# load the kernels from the cache (src/khepera_sim/__pycache__).
import khepera_sim.raycast  # noqa: E402,F401


_DOMAINS = itertools.count()


def _module_domain(k: int) -> int:
    """ROS domain of the k-th test module: steps of 4 (an evaluation's workers take the next
    ones); under pytest-xdist each worker has a range of its own."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")            # "gw0", "gw1", ...
    if worker is None:
        return 1 + (int(os.environ["ROS_DOMAIN_ID"]) - 1 + 4 * k) % 97
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    span = 96 // count
    return 1 + int(worker[2:]) * span + (4 * k) % (span - 4)


@pytest.fixture(scope="module", autouse=True)
def _fresh_ros_domain():
    """Each test module on a domain of its own: its processes never meet what an earlier
    module (or the other worker) left behind."""
    previous = os.environ["ROS_DOMAIN_ID"]
    os.environ["ROS_DOMAIN_ID"] = str(_module_domain(next(_DOMAINS)))
    yield
    os.environ["ROS_DOMAIN_ID"] = previous
