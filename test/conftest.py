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


@pytest.fixture(scope="module", autouse=True)
def _fresh_ros_domain():
    """Each test module on a domain of its own (stepping by 4: an evaluation's workers take
    the next ones): a module's processes never meet what an earlier module left behind."""
    base = int(os.environ["ROS_DOMAIN_ID"])
    previous = os.environ["ROS_DOMAIN_ID"]
    os.environ["ROS_DOMAIN_ID"] = str(1 + (base - 1 + 4 * next(_DOMAINS)) % 97)
    yield
    os.environ["ROS_DOMAIN_ID"] = previous
