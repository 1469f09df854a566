"""Command line: the simulator alone with the trivial wandering controller.

    python scripts/sim.py [--seed N] [--rate 1.0|max] [--duration S] [--world FILE]
                          [--robot-config FILE] [--robots 1|2]
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import time


def _parse(argv):
    parser = argparse.ArgumentParser(prog="sim.py", description="Khepera simulator with a trivial wandering controller")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rate", default="1.0", help="multiple of real time, or 'max' (default 1.0)")
    parser.add_argument("--duration", type=float, default=0.0, help="simulated seconds (default 0 = until Ctrl-C)")
    parser.add_argument("--world", default="", help="world YAML (default khepera_sim/defaults/world.yaml)")
    parser.add_argument("--robot-config", default="", help="robot YAML (default khepera_sim/defaults/khepera.yaml)")
    parser.add_argument("--robots", type=int, choices=(1, 2), default=1)
    return parser.parse_args(argv)


def main(argv=None) -> int:
    """Run until --duration or SIGINT/SIGTERM; print a summary. Exit 2 on bad config."""
    args = _parse(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    from .config import ConfigError, load_config
    from .node import parse_rate
    try:
        parse_rate(args.rate)
        if args.duration < 0:
            raise ValueError(f"--duration must be >= 0, got {args.duration:g}")
        config = load_config(args.world or None, args.robot_config or None)
    except (ConfigError, ValueError) as exc:
        print(f"sim.py: error: {exc}", file=sys.stderr)
        return 2

    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    from .node import KheperaSimNode
    from .wander import WanderNode

    stop = []
    # Own handlers: rclpy's would not stop our loop on SIGTERM.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, lambda signum, frame: stop.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    sim = wander = None
    wall0 = time.monotonic()
    try:
        sim = KheperaSimNode(seed=args.seed, rate=args.rate, duration=args.duration, robots=args.robots,
                             world=args.world, robot_config=args.robot_config)
        wander = WanderNode(sim.world.names, config.robot["wander"])
        executor = EventsExecutor()
        executor.add_node(sim)
        executor.add_node(wander)
        while not stop and not sim.finished:
            executor.spin_once(timeout_sec=0.1)
        wall = time.monotonic() - wall0
        s = sim.stats()
        print(f"sim time {s['trial_time']:.2f} s, wall time {wall:.2f} s, real-time factor "
              f"{s['trial_time'] / max(wall, 1e-9):.1f}x, feedings {s['feedings']}, alive {s['alive']}"
              + (" (stopped by signal)" if stop else ""), flush=True)
        executor.shutdown()
    finally:
        for node in (wander, sim):
            if node is not None:
                node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0
