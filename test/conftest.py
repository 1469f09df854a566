"""Shared test setup: every ROS process a test starts stays on this host, on a domain of its own."""
import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# One domain per pytest process; parallel test runs on one machine do not see each other.
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))

# Compile (or load) the simulator's numba kernels once here, before any test starts a
# simulator process: on a fresh checkout the first compile takes seconds, and a process
# that pays it while a test waits for its first message would look hung. Later processes
# load the kernels from the cache (src/khepera_sim/__pycache__).
import khepera_sim.raycast  # noqa: E402,F401
