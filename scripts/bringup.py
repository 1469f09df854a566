#!/usr/bin/env python3
"""Start the Khepera simulator and a strategy's controller, every schema a ROS 2 node.

    python scripts/bringup.py foraging                      # top strategy, real time, 120 s
    python scripts/bringup.py foraging --strategy random_wandering --rate max --summary run.json
    python scripts/bringup.py conflict --strategy reactive_yielding --hosting per-node

While it runs, a status line shows simulated time, energy, feedings and the drive in
control; Ctrl-C or SIGTERM stops every process it started and prints the summary.
Watch percepts from another shell with `ros2 topic echo /khepera1/position_sense/percept`
(same ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))  # run from a checkout without installing

from experiment_harness.commands.bringup import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
