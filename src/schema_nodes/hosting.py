"""Running schema nodes: all in one process and executor, one process per node, or per layer.

:class:`Host` builds the nodes of one or more robots' graphs. ``mode="single"`` adds
every schema node plus caller-supplied extra nodes (e.g. the simulator) to ONE executor
in this process; ``"per-node"`` / ``"per-layer"`` start child processes
(``python -m schema_nodes.host``) under a :class:`Supervisor` and keep only the extra
nodes here. The caller drives the executor: :meth:`Host.spin_until`, :meth:`Host.spin`.
"""
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from typing import Callable, Dict, Iterable, List, Optional, Sequence

import rclpy

from . import middleware
from .graph import Graph
from .node import SchemaNode, graph_specs
from .transport import LocalBus

MODES = ("single", "per-layer", "per-node")


def default_executor(context=None):
    """EventsExecutor (measured ~25x cheaper per topic hop here than SingleThreaded)."""
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


def ros_env(env: Optional[dict] = None) -> dict:
    """Environment for a child: LOCALHOST discovery, this process's ROS_DOMAIN_ID and the
    run's middleware transport (schema_nodes.middleware)."""
    env = dict(os.environ if env is None else env)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    middleware.transport_env(env)
    env.setdefault("ROS_DOMAIN_ID", os.environ.get("ROS_DOMAIN_ID", "0"))
    src = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def process_cpu(pids) -> float:
    """CPU seconds (user + system, all threads) the live processes ``pids`` have used so far;
    Linux's /proc/<pid>/stat (0.0 where it cannot be read: another system, a process gone)."""
    ticks_per_s = os.sysconf("SC_CLK_TCK")
    total = 0
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as handle:
                fields = handle.read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        total += int(fields[11]) + int(fields[12])         # utime, stime (clock ticks)
    return total / ticks_per_s


def _die_with_parent():
    """preexec_fn: own process group, and SIGTERM when the parent dies (Linux), so no orphans."""
    os.setpgid(0, 0)
    try:
        import ctypes
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)          # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - best effort off Linux; the supervisor still stops us
        pass


class Supervisor:
    """Starts child processes, each in its own process group, and stops all of them together.

    ``stop_all`` sends SIGTERM to every child's process group, waits, then SIGKILLs.
    ``install_signal_handlers`` makes Ctrl-C / SIGTERM stop the children first.
    ``check()`` returns the children that died; the caller (Host) then stops the rest.
    """

    GRACE = 20.0   # seconds a child has to stop after SIGTERM before it is killed

    def __init__(self, env: Optional[dict] = None):
        self.env = ros_env(env)
        self.children: Dict[str, subprocess.Popen] = {}
        self.failures: List[str] = []
        self.expected: set = set()        # children killed on purpose (fault injection)
        self._argv: Dict[str, tuple] = {}
        self._stopping = False
        self._old_handlers = {}

    def start(self, name: str, argv: Sequence[str], log=None) -> subprocess.Popen:
        """Start ``argv`` as child ``name``."""
        proc = subprocess.Popen(list(argv), env=self.env, preexec_fn=_die_with_parent,
                                stdout=log, stderr=subprocess.STDOUT if log is not None else None)
        self.children[name] = proc
        self._argv[name] = (list(argv), log)
        self.expected.discard(name)
        return proc

    def kill(self, name: str, timeout: float = 2.0) -> None:
        """Fault injection: SIGKILL child ``name``'s process group; not counted as a failure."""
        proc = self.children[name]
        self.expected.add(name)
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            pass

    def restart(self, name: str) -> subprocess.Popen:
        """Start child ``name`` again with its original command line."""
        argv, log = self._argv[name]
        return self.start(name, argv, log)

    def pids(self) -> List[int]:
        """PIDs of all children ever started."""
        return [p.pid for p in self.children.values()]

    def check(self) -> List[str]:
        """Names of children that exited (recorded as failures unless we are stopping them)."""
        dead = []
        for name, proc in self.children.items():
            if proc.poll() is not None and not self._stopping and name not in self.expected:
                msg = f"child {name} (pid {proc.pid}) exited with status {proc.returncode}"
                if msg not in self.failures:
                    self.failures.append(msg)
                    dead.append(name)
        return dead

    def stop_all(self, timeout: float = GRACE) -> None:
        """SIGTERM every child's process group, wait up to ``timeout``, then SIGKILL the rest.

        The grace period is long because a child killed while it writes to another process's
        shared-memory port leaves that port locked (Fast DDS), and whoever writes to it next
        blocks; a healthy child stops in well under a second, a loaded one in a few."""
        self._stopping = True
        for proc in self.children.values():
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout
        for proc in self.children.values():
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for proc in self.children.values():
            for target in (lambda: os.killpg(proc.pid, signal.SIGKILL), proc.kill):
                if proc.poll() is None:
                    try:
                        target()
                    except (ProcessLookupError, PermissionError):
                        pass
            try:
                proc.wait(2.0)
            except subprocess.TimeoutExpired:
                pass

    @property
    def returncode(self) -> int:
        """0 if no child failed, else 1."""
        return 1 if self.failures else 0

    def install_signal_handlers(self) -> None:
        """On SIGINT / SIGTERM: stop every child, then raise KeyboardInterrupt (main thread only)."""
        def handler(signum, frame):
            self.stop_all()
            raise KeyboardInterrupt(f"signal {signum}")
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old_handlers[sig] = signal.signal(sig, handler)

    def restore_signal_handlers(self) -> None:
        """Undo :meth:`install_signal_handlers`."""
        for sig, old in self._old_handlers.items():
            signal.signal(sig, old)
        self._old_handlers.clear()


class ChildFailed(RuntimeError):
    """A supervised child process died; every other child was stopped."""


def groups(graphs: Iterable[Graph], mode: str, isolate: Iterable = ()) -> Dict[str, List[str]]:
    """Process name -> ["robot/schema", ...] for a multi-process mode.

    ``isolate``: (robot, schema) pairs that get a process of their own in any mode (so a
    fault can kill exactly that node).
    """
    isolate = set(map(tuple, isolate))
    out: Dict[str, List[str]] = {}
    for graph in graphs:
        for name in graph.schemas:
            if mode == "per-node" or (graph.robot, name) in isolate:
                key = f"{graph.robot}.{name}"
            else:
                key = f"{graph.robot}.{graph.owner(name) or 'shared'}"
            out.setdefault(key, []).append(f"{graph.robot}/{name}")
    return out


class Host:
    """Hosts the schema nodes of ``graphs`` plus ``extra_nodes`` (factories ``f(context) -> Node``).

    ``executor``: a factory ``f(context=...)`` (default EventsExecutor). Timeouts go to
    every SchemaNode (a last resort that marks a trial degraded, see SchemaNode). ``only`` (single mode): host just these "robot/schema" names.
    ``local_bus`` (single mode): hand activation and suppression between the hosted
    schema nodes in-process (see node.LocalBus); the topics are still published whenever
    anyone else subscribes. ``local_inputs`` (single mode, with the local bus): an extra
    node with ``attach_local_inputs(bus)`` (the simulator) feeds the sensors in-process;
    sensor inputs it does not deliver are subscribed over DDS. ``run_token``
    (:class:`~schema_nodes.runtoken.RunToken`): the run's token, handed to every schema node
    (children get it in their environment): they then take only the run's trials and sign
    their acks and wheel commands. ``percept_topics``: a fired direct source's percept is read
    from its percept topic (default) instead of a ``get_percept`` call (see
    ProtocolSpec.from_graph; ``bench.py graph`` measures both). Use as a context manager or
    call :meth:`shutdown`.
    """

    def __init__(self, graphs, mode: str = "single", extra_nodes: Iterable[Callable] = (), executor=None,
                 context=None, silent_timeout: float = 30.0, percept_timeout: float = 20.0,
                 child_log=None, install_signal_handlers: bool = False, only: Optional[Iterable[str]] = None,
                 local_bus: bool = True, isolate: Iterable = (), local_inputs: bool = False,
                 run_token=None, percept_topics: bool = True):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, not {mode!r}")
        if not silent_timeout > percept_timeout > 0:
            # A schema whose percept request timed out reports late; its receivers must not
            # mistake it for a silent source, so the silent timeout must be the longer one.
            raise ValueError(f"need silent_timeout ({silent_timeout}) > percept_timeout ({percept_timeout}) > 0")
        self.graphs = [graphs] if isinstance(graphs, Graph) else list(graphs)
        for graph in self.graphs:
            graph.validate()
        self.mode = mode
        self._timeouts = (silent_timeout, percept_timeout)
        self._percept_topics = percept_topics
        self._isolate = list(isolate)
        self.run_token = run_token
        self._doomed: list = []          # killed nodes, destroyed at revive or shutdown (see kill)
        self._own_context = context is None
        self.context = context if context is not None else rclpy.Context()
        if not self.context.ok():
            middleware.configure_process()
            rclpy.init(context=self.context)
        self.executor = (executor or default_executor)(context=self.context)
        self.nodes = []
        self.supervisor: Optional[Supervisor] = None
        self.bus = None
        self._graph_file = None
        try:
            if mode == "single":
                only = None if only is None else set(only)
                hosted = {(g.robot, n) for g in self.graphs for n in g.schemas
                          if only is None or f"{g.robot}/{n}" in only}
                self.bus = LocalBus(hosted, local_inputs=local_inputs) if local_bus else None
                for graph in self.graphs:
                    specs = graph_specs(graph, percept_topics)
                    for name in graph.schemas:
                        if only is not None and f"{graph.robot}/{name}" not in only:
                            continue      # hosted elsewhere (or deliberately absent)
                        self._add(SchemaNode(graph, name, context=self.context, silent_timeout=silent_timeout,
                                             percept_timeout=percept_timeout, local_bus=self.bus,
                                             run_token=run_token, percept_topics=percept_topics, specs=specs))
            else:
                self._start_children(mode, silent_timeout, percept_timeout, child_log, install_signal_handlers)
            for factory in extra_nodes:
                self._add(factory(self.context))
            if self.bus is not None and self.bus.local_inputs:
                # An in-process simulator hands its sensor topics to our sensors directly
                # (and to DDS for DDS subscribers): see LocalBus.local_input_topics.
                for node in self.nodes:
                    attach = getattr(node, "attach_local_inputs", None)
                    if callable(attach) and not isinstance(node, SchemaNode):
                        attach(self.bus)
                self.bus.inputs_settled()
        except BaseException:
            self.shutdown()
            raise

    def _add(self, node) -> None:
        self.nodes.append(node)
        self.executor.add_node(node)

    def _start_children(self, mode, silent_timeout, percept_timeout, child_log, install_handlers) -> None:
        fd, self._graph_file = tempfile.mkstemp(prefix="schema_graphs_", suffix=".json")
        with os.fdopen(fd, "w") as handle:
            json.dump([g.to_dict() for g in self.graphs], handle)
        self.supervisor = Supervisor(dict(os.environ, **self.run_token.env()) if self.run_token else None)
        if install_handlers:
            self.supervisor.install_signal_handlers()
        for name, members in groups(self.graphs, mode, self._isolate).items():
            argv = [sys.executable, "-m", "schema_nodes.host", "--graph", self._graph_file,
                    "--only", ",".join(members), "--silent-timeout", str(silent_timeout),
                    "--percept-timeout", str(percept_timeout)] + ([] if self._percept_topics else ["--percept-service"])
            self.supervisor.start(name, argv, log=child_log)

    # ------------------------------------------------------------------ counts
    def schema_count(self) -> int:
        """Schema nodes across all graphs (= trial acks to expect per trial)."""
        return sum(g.schema_count() for g in self.graphs)

    def pids(self) -> List[int]:
        """PIDs of the child processes (empty in single mode)."""
        return self.supervisor.pids() if self.supervisor else []

    # ------------------------------------------------------------------ fault injection
    def kill(self, robot: str, schema: str) -> None:
        """End schema node ``robot/schema``: its process (multi-process modes: it must be
        alone in it, see ``isolate``), or the node itself (single mode: it stops at once -
        no reports, no answers - and is destroyed when it is revived or the host shuts down).
        Why not at once: destroying publishers with matched-event callbacks while the
        EventsExecutor spins can crash the process (ros2/rclpy#1644; seen as a segfault in
        the spin after a kill fault)."""
        if self.supervisor is not None:
            name = f"{robot}.{schema}"
            if name not in self.supervisor.children:
                raise ValueError(f"{robot}/{schema} does not have a process of its own (pass isolate=)")
            self.supervisor.kill(name)
            return
        for node in self.nodes:
            if isinstance(node, SchemaNode) and node.robot == robot and node.schema.name == schema:
                node.kill()
                self.nodes.remove(node)
                self._doomed.append(node)
                return
        raise ValueError(f"no live schema node {robot}/{schema} in this host")

    def revive(self, robot: str, schema: str) -> None:
        """Start a killed schema node again (a fresh node / process)."""
        if self.supervisor is not None:
            self.supervisor.restart(f"{robot}.{schema}")
            return
        self._reap()
        graph = next(g for g in self.graphs if g.robot == robot)
        if self.bus is not None:
            self.bus.hosted.add((robot, schema))
        self._add(SchemaNode(graph, schema, context=self.context, silent_timeout=self._timeouts[0],
                             percept_timeout=self._timeouts[1], local_bus=self.bus, run_token=self.run_token,
                             percept_topics=self._percept_topics))

    def _reap(self) -> None:
        while self._doomed:
            node = self._doomed.pop()
            try:
                self.executor.remove_node(node)
            except Exception:  # noqa: BLE001 - destroying anyway
                pass
            node.destroy_node()

    # ------------------------------------------------------------------ spinning
    def check_children(self) -> None:
        """Raise :class:`ChildFailed` (after stopping all children) if any child died."""
        if self.supervisor is not None:
            dead = self.supervisor.check()
            if dead:
                self.supervisor.stop_all()
                raise ChildFailed("; ".join(self.supervisor.failures))

    def spin_once(self, timeout: float = 0.05) -> None:
        """Handle pending callbacks for up to ``timeout`` seconds."""
        self.executor.spin_once(timeout_sec=timeout)

    def spin_until(self, predicate: Callable[[], bool], timeout: float, step: float = 0.02) -> bool:
        """Spin until ``predicate()`` is true (True) or ``timeout`` wall seconds passed (False)."""
        deadline = time.monotonic() + timeout
        next_check = 0.0
        while not predicate():
            now = time.monotonic()
            if now >= deadline:
                return False
            if now >= next_check:
                self.check_children()
                next_check = now + 0.2
            self.executor.spin_once(timeout_sec=min(step, max(0.0, deadline - now)))
        return True

    def spin(self) -> int:
        """Spin until shutdown or a child failure; returns the exit status."""
        try:
            while self.context.ok():
                self.spin_until(lambda: False, 1.0)
        except ChildFailed as err:
            print(f"schema host: {err}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            pass
        return self.supervisor.returncode if self.supervisor else 0

    # ------------------------------------------------------------------ teardown
    def shutdown(self) -> int:
        """Destroy our nodes and shut the context down, then stop the children; returns the
        exit status.

        Ours first, while every child is alive: destroying a node writes to the other
        processes' shared-memory ports, and the port of a child killed while it held that
        port's lock (one that did not stop within the grace period) would block the writer
        for good.
        """
        if self.supervisor is not None:
            self.supervisor.check()           # a child that died during the run is a failure
        self._reap()
        for node in self.nodes:
            try:
                self.executor.remove_node(node)
            except Exception:  # noqa: BLE001 - tearing down anyway
                pass
            node.destroy_node()
        self.nodes = []
        if self._graph_file and os.path.exists(self._graph_file):
            os.unlink(self._graph_file)
            self._graph_file = None
        if self._own_context and self.context.ok():
            try:
                self.executor.shutdown()
            except Exception:  # noqa: BLE001
                pass
            rclpy.shutdown(context=self.context)
        status = 0
        if self.supervisor is not None:
            self.supervisor.stop_all()
            self.supervisor.restore_signal_handlers()
            status = self.supervisor.returncode
        return status

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.shutdown()
        return False
