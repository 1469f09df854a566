#!/usr/bin/env python3
"""Print a schema's percepts as they are published: `ros2 topic echo` for machines without
the ros2 command line (the pip-installed rclpy is enough).

    python examples/echo_percept.py /khepera1/feeder_sense/percept [--count N] [--wait S]

A plain subscription with the default QoS (reliable, volatile, depth 10), as `ros2 topic
echo` makes. Run it on the ROS_DOMAIN_ID the bringup printed, with
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST. Exits 0 after --count messages, 1 if none came
within --wait seconds of wall time (default: wait for ever). "listening on TOPIC" goes to
stderr once the subscription exists.
"""
import argparse
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import String


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("topic", help="e.g. /khepera1/feeder_sense/percept")
    parser.add_argument("--count", type=int, default=0, help="stop after this many messages (0: never)")
    parser.add_argument("--wait", type=float, default=0.0, help="give up after this many seconds (0: never)")
    args = parser.parse_args(argv)
    rclpy.init()
    node = rclpy.create_node("echo_percept")
    heard = []

    def on_message(msg):
        heard.append(msg.data)
        print(msg.data, flush=True)

    node.create_subscription(String, args.topic, on_message, 10)
    # On stderr, so stdout stays the messages alone: a script may start the run once we listen.
    print(f"listening on {args.topic}", file=sys.stderr, flush=True)
    start = node.get_clock().now()  # wall clock: this node does not use /clock
    try:
        while rclpy.ok() and not (args.count and len(heard) >= args.count):
            rclpy.spin_once(node, timeout_sec=0.2)
            if args.wait and not heard and (node.get_clock().now() - start).nanoseconds > args.wait * 1e9:
                print(f"no message on {args.topic} within {args.wait:g} s", file=sys.stderr)
                return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
