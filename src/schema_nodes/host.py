"""Child-process entry point: ``python -m schema_nodes.host --graph FILE.json --only robot/a,robot/b``.

FILE holds a list of :meth:`Graph.to_dict` graphs (or one). The process hosts the named
schemas in one EventsExecutor until SIGTERM / SIGINT or until its parent dies.
"""
import argparse
import json
import os
import signal
import sys
import threading
import time

import rclpy

from .graph import Graph
from .hosting import default_executor
from .node import SchemaNode
from .transport import CLOCK_TOPIC, LocalBus
from .runtoken import RunToken


# [wall s] longest teardown (nodes destroyed, rclpy shut down) before SIGALRM ends the process;
# it changes nothing of a run: the host leaves only once it was told to or its parent died.
TEARDOWN_LIMIT = 20


def watch_parent(parent: int) -> None:
    """A daemon thread that arms the teardown limit once the parent is gone: the main loop
    notices that too, unless the main thread is stuck in the middleware, where a Python
    signal handler never runs (SIGALRM's default action needs none). The thread itself
    needs Python's lock: a call stuck while holding it (seen in Fast DDS's shared-memory
    transport, which rmw_fastrtps adds under the LOCALHOST range) keeps it from running too."""
    def watch():
        while os.getppid() == parent:
            time.sleep(1.0)
        signal.alarm(TEARDOWN_LIMIT)
    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


# Benchmark aid: COUNTS_VARIABLE=DIR writes DIR/<pid>.json (write_counts) as the process ends.
COUNTS_VARIABLE = "SCHEMA_NODES_COUNTS"


def write_counts(folder: str, nodes) -> None:
    """What this process took from DDS: ``dds_heard``, the messages and service calls its
    schema nodes took (SchemaNode.dds_heard), and ``clock_subscriptions``, its ``/clock``
    subscriptions (one delivery each per simulated tick). ``bench.py stack --hosting``
    reads them."""
    # rclpy's own (use_sim_time) or the one a LocalBus follows for all (LocalBus.follow_clock)
    clocks = sum(1 for node in nodes for sub in node.subscriptions if sub.topic_name == CLOCK_TOPIC)
    counts = {"dds_heard": sum(node.dds_heard for node in nodes), "clock_subscriptions": clocks}
    try:
        with open(os.path.join(folder, f"{os.getpid()}.json"), "w") as handle:
            json.dump(counts, handle)
    except OSError as err:
        print(f"schema_nodes.host: cannot write the counts to {folder}: {err}", file=sys.stderr)


def main(argv=None) -> int:
    """Parse arguments, host the selected schemas, spin."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--graph", required=True, help="JSON file from Graph.to_dict() (a list or one graph)")
    parser.add_argument("--only", default="", help="comma-separated robot/schema (or schema) names; default all")
    parser.add_argument("--silent-timeout", type=float, default=30.0)
    parser.add_argument("--percept-timeout", type=float, default=20.0)
    parser.add_argument("--percept-service", action="store_true",
                        help="read every percept through get_percept (no percept-topic shortcut)")
    args = parser.parse_args(argv)
    with open(args.graph) as handle:
        data = json.load(handle)
    graphs = [Graph.from_dict(d) for d in (data if isinstance(data, list) else [data])]
    wanted = {w for w in args.only.split(",") if w}
    parent = os.getppid()

    stop = {"flag": False}

    def on_signal(signum, frame):
        stop["flag"] = True
        signal.signal(signum, signal.SIG_DFL)   # asked twice: go at once
        signal.alarm(TEARDOWN_LIMIT)            # and in any case within the limit
    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    watch_parent(parent)
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    executor = default_executor(context)
    hosted = {(g.robot, n) for g in graphs for n in g.schemas
              if not wanted or n in wanted or f"{g.robot}/{n}" in wanted}
    bus = LocalBus(hosted) if len(hosted) > 1 else None      # several schemas in this process
    token = RunToken.from_env()                               # the parent run's, if it has one
    nodes = []
    for graph in graphs:
        graph.validate()
        for name in graph.schemas:
            if not wanted or name in wanted or f"{graph.robot}/{name}" in wanted:
                node = SchemaNode(graph, name, context=context, silent_timeout=args.silent_timeout,
                                  percept_timeout=args.percept_timeout, local_bus=bus, run_token=token,
                                  percept_topics=not args.percept_service)
                nodes.append(node)
                executor.add_node(node)
    if not nodes:
        print(f"schema_nodes.host: nothing selected by --only {args.only!r}", file=sys.stderr)
        return 2
    if bus is not None:
        bus.follow_clock(nodes[0])              # one /clock delivery per tick for all of them
    try:
        while not stop["flag"] and context.ok():
            executor.spin_once(timeout_sec=0.2)
            if os.getppid() != parent:          # orphaned: the parent died without stopping us
                break
    finally:
        # Leaving is not negotiable: a teardown stuck in the middleware (seen after an
        # interrupted run: children alive an hour later, ignoring SIGTERM) ends the process.
        signal.alarm(TEARDOWN_LIMIT)
        if os.environ.get(COUNTS_VARIABLE):
            write_counts(os.environ[COUNTS_VARIABLE], nodes)
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.shutdown(context=context)
    return 0


if __name__ == "__main__":
    if os.environ.get("SCHEMA_NODES_PROFILE"):
        # Benchmark aid: SCHEMA_NODES_PROFILE=DIR writes DIR/<pid>.prof (cProfile) at exit.
        import cProfile
        profiler = cProfile.Profile()
        status = profiler.runcall(main)
        profiler.dump_stats(os.path.join(os.environ["SCHEMA_NODES_PROFILE"], f"{os.getpid()}.prof"))
        sys.exit(status)
    sys.exit(main())
