"""Benchmark: the 20-schema example graph (examples.bench_graph) driven in lockstep at 64 ms
ticks by a fake sensor publisher, all nodes in one process vs one process per node.

``rtf = 0.064 s * ticks / wall s`` over the timed ticks (start-up and warm-up excluded).
"""
import math
import os
import time

from .examples import FREE, LockstepDriver, bench_graph
from .hosting import Host


def _script(ticks: int):
    # Mostly free space with an obstacle every 7th tick, so suppression and memory run too.
    near = [0.02, 0.04] + [math.inf] * 4
    return [near if k % 7 == 3 else FREE for k in range(ticks)]


def measure(mode: str, ticks: int = 400, warmup: int = 20, timeout: float = 120.0,
            percept_topics: bool = True) -> dict:
    """Run ``ticks`` lockstep ticks of the bench graph in ``mode``; returns rtf and ms per tick.
    ``percept_topics=False``: every percept through get_percept (no percept-topic reads)."""
    graph = bench_graph()
    holder = {}

    def driver(context):
        holder["d"] = LockstepDriver(context, graph.robot, _script(ticks + warmup), start_tick=1,
                                     expected_acks=graph.schema_count(), command_timeout=10.0)
        return holder["d"]

    with Host(graph, mode=mode, extra_nodes=[driver], child_log=open(os.devnull, "w"),
              percept_topics=percept_topics) as host:
        d = holder["d"]
        if not host.spin_until(lambda: len(d.commands) >= warmup, timeout):
            raise RuntimeError(f"{mode}: graph did not start ({len(d.acks)} acks, {len(d.commands)} ticks)")
        t0, n0 = time.monotonic(), len(d.commands)
        if not host.spin_until(lambda: d.done, timeout):
            raise RuntimeError(f"{mode}: only {len(d.commands)} ticks in {timeout} s")
        wall = time.monotonic() - t0
        n = len(d.commands) - n0
        if d.timeouts:
            raise RuntimeError(f"{mode}: {d.timeouts} command timeouts")
    return {"rtf": round(0.064 * n / wall, 2), "ms_per_tick": round(1000.0 * wall / n, 3), "ticks": n,
            "schemas": graph.schema_count()}


def run() -> dict:
    """{"single", "per_node", "per_node_percept_service": {"rtf", "ms_per_tick"}, ...}: the last
    reads every percept through get_percept; ``percept_topic_gain`` = its ms per tick over
    per_node's (what the percept-topic shortcut saves across processes)."""
    out = {"single": measure("single", ticks=1000), "per_node": measure("per-node", ticks=300),
           "per_node_percept_service": measure("per-node", ticks=300, percept_topics=False)}
    out["percept_topic_gain"] = round(out["per_node_percept_service"]["ms_per_tick"]
                                      / out["per_node"]["ms_per_tick"], 2)
    return out


if __name__ == "__main__":
    import json
    print(json.dumps(run()))
