"""Where an evaluation's worker jobs run when not as child processes here: on a Ray cluster.

A job is the command `Evaluation.start` would run locally (`python -m
experiment_harness.evaluation worker ...`). `RayBackend.launch` runs that same command in
a Ray task - one CPU each, on whichever node Ray picks - and streams its output lines
back, so a trial's result cannot depend on where it ran. The command's ROS domain and
`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST` travel with it: each job's nodes talk only to
each other, on their host, on a domain of their own.

Without an address a local cluster starts that listens on 127.0.0.1 only (see
`LOOPBACK_ONLY`); with one, the driver joins that cluster (`ray start --head` /
`ray start --address`, docs/cluster.md). Ray is an optional extra (`pip install .[ray]`):
nothing here imports it before a backend is made.
"""
from __future__ import annotations

import importlib.util
import itertools
import os
import selectors
import signal
import subprocess
import sys
import threading

SRC = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Ray on Linux replaces a loopback node address by the machine's routable one (for both
# `ray start --node-ip-address=127.0.0.1` and `ray.init`) and then listens on every
# interface. Its single-machine mode - what it runs on macOS and Windows - takes the
# loopback address and listens there only; this variable selects it. No usage reports.
LOOPBACK_ONLY = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}
LOCAL_OBJECT_STORE = 128 * 1024 * 1024  # bytes: trial lines are small; Ray's default is 30% of memory
STOP_GRACE = 10.0                       # s for a cancelled job to stop its worker process
FORCED_STOP = 120.0                     # s for a force-cancelled one (a busy machine is slow to reap)
LOCAL_START_ATTEMPTS = 3


class BackendError(RuntimeError):
    """A backend that cannot be used (Ray missing, cluster unreachable); one line for the user."""


def ray_available() -> bool:
    return importlib.util.find_spec("ray") is not None


def _run_job(argv_tail, overrides, cwd):
    """Ray task body: run the worker command here, yield ("out"|"err", line), then ("exit", code)."""
    env = dict(os.environ, **overrides)
    env["PYTHONPATH"] = SRC + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    proc = subprocess.Popen([sys.executable, *argv_tail], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            cwd=cwd if os.path.isdir(cwd) else None)
    try:
        sel = selectors.DefaultSelector()
        sel.register(proc.stdout, selectors.EVENT_READ, "out")
        sel.register(proc.stderr, selectors.EVENT_READ, "err")
        streams = 2
        while streams:
            for key, _ in sel.select():
                line = key.fileobj.readline()
                if not line:
                    sel.unregister(key.fileobj)
                    streams -= 1
                    continue
                yield key.data, line
        yield "exit", proc.wait()
    finally:  # also on ray.cancel (a KeyboardInterrupt here): the worker process goes too
        _stop_process_group(proc)


def _stop_process_group(proc) -> None:
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    except ProcessLookupError:
        pass


class RayJob:
    """One job on the cluster, looking like the Popen that `Evaluation.collect` reads:
    `stdout`/`stderr` are pipes a thread fills from the task's stream; `wait`/`poll` give
    the worker's exit code (1 when the task itself failed, its error on `stderr`)."""

    _labels = itertools.count(1)

    def __init__(self, generator):
        import ray
        self._ray, self.generator = ray, generator
        self.pid = next(self._labels)  # a label for the messages, not a process here
        self.returncode = None
        self._done = threading.Event()
        out_r, out_w = os.pipe()
        err_r, err_w = os.pipe()
        self.stdout, self.stderr = os.fdopen(out_r), os.fdopen(err_r)
        self._sinks = {"out": os.fdopen(out_w, "w"), "err": os.fdopen(err_w, "w")}
        self._thread = threading.Thread(target=self._pump, name=f"ray-job-{self.pid}", daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        code = 1
        try:
            for ref in self.generator:
                kind, payload = self._ray.get(ref)
                if kind == "exit":
                    code = payload
                    continue
                self._sinks[kind].write(payload)
                self._sinks[kind].flush()
        except Exception as err:  # noqa: BLE001 - a lost node, a cancelled task: reported as the job's failure
            self._sinks["err"].write(f"ray job failed: {type(err).__name__}: {err}\n")
        finally:
            for sink in self._sinks.values():
                sink.close()
            self.returncode = code
            self._done.set()

    def poll(self):
        return self.returncode if self._done.is_set() else None

    def wait(self, timeout=None):
        if not self._done.wait(timeout):
            raise subprocess.TimeoutExpired(f"ray job {self.pid}", timeout)
        return self.returncode


class RayBackend:
    """Runs evaluation jobs as Ray tasks: on a local loopback-only cluster, or on `address`."""

    def __init__(self, address: str | None = None, num_cpus: int | None = None):
        if not ray_available():
            raise BackendError("--backend ray needs Ray, an optional extra: pip install .[ray] "
                               "(or pip install -r requirements-ray.txt)")
        if address is None:
            os.environ.update(LOOPBACK_ONLY)  # before Ray is imported: it reads them once, at import
        else:
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        import ray
        self._ray = ray
        self.address = address
        runtime_env = {"env_vars": {"PYTHONPATH": SRC}}  # the workers import this module from this checkout
        try:
            if address is None:
                self._start_local(num_cpus, runtime_env)
                self._check_loopback()
            else:
                ray.init(address=address, log_to_driver=False, runtime_env=runtime_env, logging_level="WARNING")
        except Exception as err:  # noqa: BLE001 - Ray raises bare Exceptions (e.g. a start-up timeout)
            self.close()
            where = f"cluster at {address}" if address else "local cluster"
            raise BackendError(f"cannot start or join the Ray {where}: {err}") from None
        self._task = ray.remote(num_cpus=1, max_retries=0)(_run_job)

    def _start_local(self, num_cpus, runtime_env) -> None:
        # Ray gives its raylet a fixed 30 s to register; on a machine loaded far beyond its
        # cores that can pass, so a local start is tried again (the cluster holds no state yet).
        for attempt in range(1, LOCAL_START_ATTEMPTS + 1):
            try:
                self._ray.init(address="local", num_cpus=num_cpus, include_dashboard=False, log_to_driver=False,
                               object_store_memory=LOCAL_OBJECT_STORE, runtime_env=runtime_env,
                               logging_level="WARNING")
                return
            except Exception:  # noqa: BLE001 - Ray raises a bare Exception for the start-up timeout
                self.close()
                if attempt == LOCAL_START_ATTEMPTS:
                    raise

    def _check_loopback(self) -> None:
        addresses = {node["NodeManagerAddress"] for node in self._ray.nodes() if node.get("Alive")}
        if addresses != {"127.0.0.1"}:  # e.g. Ray imported before LOOPBACK_ONLY was set
            raise RuntimeError(f"the local cluster's node address is {', '.join(sorted(addresses))}, "
                               "not 127.0.0.1 only")

    @property
    def cluster_address(self) -> str:
        """HOST:PORT of the cluster's GCS, for another driver's ``--address``."""
        return self._ray.get_runtime_context().gcs_address

    def launch(self, argv, env) -> RayJob:
        """Run `argv` ([python, args...]) with what `env` changes in this process's environment."""
        overrides = {k: v for k, v in env.items() if os.environ.get(k) != v and k != "PYTHONPATH"}
        return RayJob(self._task.remote(list(argv[1:]), overrides, os.getcwd()))

    def warm_up(self, workers: int) -> None:
        """Run `workers` empty jobs at once, so that the cluster has started that many worker
        processes (each sets up the runtime environment and imports this module once)
        before anything is timed; a benchmark's first run would otherwise pay for them."""
        jobs = [self.launch([sys.executable, "-c", "pass"], dict(os.environ)) for _ in range(workers)]
        codes = [job.wait() for job in jobs]
        if any(codes):
            raise BackendError(f"the cluster's warm-up jobs failed: {jobs[0].stderr.read().strip()}")

    def stop(self, jobs) -> None:
        """Cancel running jobs (each stops its worker process), forcibly after STOP_GRACE."""
        running = [job for job in jobs if job.poll() is None]
        for job in running:
            self._ray.cancel(job.generator)
        for job in running:
            try:
                job.wait(timeout=STOP_GRACE)
            except subprocess.TimeoutExpired:
                self._ray.cancel(job.generator, force=True)
                try:
                    job.wait(timeout=FORCED_STOP)
                except subprocess.TimeoutExpired:
                    pass  # its thread is a daemon: it ends with this process

    def close(self) -> None:
        """Leave the cluster; a local one stops with it."""
        if self._ray.is_initialized():
            self._ray.shutdown()


def make(name: str, address: str | None = None, jobs: int | None = None):
    """The backend named on a command line: None for "local" (child processes here)."""
    if name == "local":
        if address:
            raise BackendError("--address joins a Ray cluster: use it with --backend ray")
        return None
    return RayBackend(address=address, num_cpus=None if address else jobs)
