"""Shared test setup: every ROS process a test starts stays on this host, on a domain of its own."""
import itertools
import os

import numpy as np
import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def _domain_range() -> tuple:
    """The ROS domains this test run may use, inclusive: ``KHEPERA_TEST_DOMAINS=LO-HI``
    (two suites on one machine, each with a range of its own), by default 1-100.
    Returns (lo, hi, error)."""
    spec = os.environ.get("KHEPERA_TEST_DOMAINS", "1-100")
    try:
        lo, hi = (int(v) for v in spec.split("-"))
    except ValueError:
        return 1, 100, f"KHEPERA_TEST_DOMAINS={spec!r}: expected LO-HI, e.g. 50-99"
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    if not 0 <= lo <= hi <= 232 or (hi - lo + 1) // 4 < workers:
        return 1, 100, f"KHEPERA_TEST_DOMAINS={spec!r}: need 0 <= LO <= HI <= 232 and 4 domains per worker"
    return lo, hi, None


_LO, _HI, _RANGE_ERROR = _domain_range()
# A test module takes a block of 4 domains (an evaluation's workers take the ones after the
# module's); under pytest-xdist each worker has blocks of its own.
_BLOCKS = (_HI - _LO + 1) // 4
# One domain per pytest process; parallel test runs on one machine do not see each other.
os.environ.setdefault("ROS_DOMAIN_ID", str(_LO + 4 * (os.getpid() % _BLOCKS)))


def pytest_configure(config):
    if _RANGE_ERROR:
        raise pytest.UsageError(_RANGE_ERROR)
    _clean_shared_memory()


def pytest_sessionfinish(session, exitstatus):
    _clean_shared_memory()


def _clean_shared_memory():
    """Remove the Fast DDS shared-memory files of dead processes (schema_nodes.middleware):
    before the tests, what earlier runs left (about 1700 such files made a run here fail to
    open its ports); after them, what tests that SIGKILL left. Only in the controlling
    process, before its workers start and after they end: never while a participant may
    be starting."""
    if os.environ.get("PYTEST_XDIST_WORKER") is None:
        from schema_nodes import middleware
        middleware.clean_shared_memory()


# Compile (or load) the simulator's numba kernels once here, before any test starts a
# simulator process: on a fresh checkout the first compile takes seconds, and a process
# that pays it while a test waits for its first message would look hung. Later processes
# load the kernels from the cache (src/khepera_sim/__pycache__). The same for the camera
# classifier's, the run table's, the panel split's and the resection's kernels (paper_trees/vision.py, localization.py),
# compiled on a schema's first image.
import khepera_sim.raycast  # noqa: E402,F401
import paper_trees.localization  # noqa: E402
import paper_trees.vision  # noqa: E402
paper_trees.vision._classify_kernel()
paper_trees.vision._run_table_kernel()
_K = np.zeros((2, 2))
_K.setflags(write=False)
paper_trees.localization._panel_split_kernel(_K)
paper_trees.localization.load_kernels()


_DOMAINS = itertools.count()


def _module_domain(k: int) -> int:
    """First ROS domain of the k-th test module's block of 4 (see _BLOCKS)."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")            # "gw0", "gw1", ...
    if worker is None:
        start = (int(os.environ["ROS_DOMAIN_ID"]) - _LO) // 4
        return _LO + 4 * ((start + k) % _BLOCKS)
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    per = _BLOCKS // count
    return _LO + 4 * (int(worker[2:]) * per + k % per)


@pytest.fixture(scope="module", autouse=True)
def _fresh_ros_domain():
    """Each test module on a domain of its own: its processes never meet what an earlier
    module (or the other worker) left behind."""
    previous = os.environ["ROS_DOMAIN_ID"]
    os.environ["ROS_DOMAIN_ID"] = str(_module_domain(next(_DOMAINS)))
    yield
    os.environ["ROS_DOMAIN_ID"] = previous


# The longest modules first (their durations in a suite run on 2 cores, longest first):
# pytest-xdist hands out work in collection order, so a long module collected last would
# run alone at the end while the other worker idles.
SLOW_FIRST = ("test_determinism.py", "test_backends.py", "test_packaging.py", "test_tune.py", "test_faults.py",
              "test_evaluation_worlds.py", "test_shutdown.py", "test_bench_cli.py", "test_schema_ros.py",
              "test_evaluation.py")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: k for k, name in enumerate(SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(SLOW_FIRST)))   # stable: the rest keep their order
