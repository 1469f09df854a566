"""Benchmark of the simulator (used by scripts/bench.py sim).

`run()` measures (1) the World alone: two robots, every sensor (camera + IR) read every
tick, no ROS, no controller (``rtf``: as the simulator runs, sensor noise drawn ahead on
a second thread; ``rtf_one_thread``: every draw on the simulating thread; ``cpu_rtf``:
against the process's CPU time, both threads); (2) the ROS node at rate max with an
in-process responder that answers every tick with a zero command (EventsExecutor, one
process).
Real-time factor = simulated seconds / wall seconds of one run.
"""
from __future__ import annotations

import os
import time

from .config import load_config

# Keep both robots alive and driving for the whole run (the bench measures all sensors).
_OVERRIDES = {"energy": {"decay_per_tick": 0.0}, "injury": {"rate": 0.0}}


def bench_world(ticks: int = 3000, seed: int = 1, noise_prefetch: bool = True) -> dict:
    """World alone: sense() + step() per tick."""
    from .world import World

    world = World(load_config(robot_overrides=_OVERRIDES), robots=2, seed=seed, noise_prefetch=noise_prefetch)
    cmds = {world.names[0]: (0.1, 0.5), world.names[1]: (0.12, -0.4)}
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(ticks):
        world.sense()
        world.step(cmds)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    sim = ticks * world.tick_period
    # cpu_rtf: the same run against this process's CPU time (less sensitive to other load
    # on the machine); load_avg_1min says how contended the machine was.
    return {"rtf": sim / wall, "ms_per_tick": 1e3 * wall / ticks, "cpu_rtf": sim / cpu,
            "ticks": ticks, "robots": 2, "load_avg_1min": os.getloadavg()[0]}


def bench_node(ticks: int = 600) -> dict:
    """ROS node at rate max + in-process zero-command responder (answers on /clock)."""
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.experimental import EventsExecutor
    from rosgraph_msgs.msg import Clock

    from .node import KheperaSimNode
    from .qos import LOCKSTEP_QOS

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        duration = ticks * load_config().robot["tick_period"]
        sim = KheperaSimNode(rate="max", duration=duration, robots=2, robot_overrides=_OVERRIDES, context=context)
        responder = rclpy.create_node("bench_responder", context=context)
        pubs = [responder.create_publisher(TwistStamped, f"/{n}/cmd_vel", LOCKSTEP_QOS) for n in sim.world.names]

        def answer(msg):
            cmd = TwistStamped()
            cmd.header.stamp = msg.clock
            for p in pubs:
                p.publish(cmd)

        responder.create_subscription(Clock, "/clock", answer, LOCKSTEP_QOS)
        executor = EventsExecutor(context=context)
        executor.add_node(sim)
        executor.add_node(responder)
        t0 = time.perf_counter()
        while not sim.finished and time.perf_counter() - t0 < 120:
            executor.spin_once(timeout_sec=0.1)
        wall = time.perf_counter() - t0
        done = sim.world.trial_tick
        executor.shutdown()
        sim.destroy_node()
        responder.destroy_node()
        return {"node_rtf": done * sim.world.tick_period / wall, "node_ms_per_tick": 1e3 * wall / max(done, 1),
                "node_ticks": done, "node_timeouts": sim.timeouts}
    finally:
        rclpy.shutdown(context=context)


def run() -> dict:
    """Both benchmarks merged into one dict (world keys first)."""
    result = bench_world()
    # The same run with every noise draw on the simulating thread: the one-core figure.
    one = bench_world(noise_prefetch=False)
    result.update(rtf_one_thread=one["rtf"], ms_per_tick_one_thread=one["ms_per_tick"])
    try:
        result.update(bench_node())
    except Exception as exc:  # the world number is the required one; report, don't hide
        result["node_error"] = repr(exc)
    return result
