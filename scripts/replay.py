#!/usr/bin/env python3
"""Re-run a recorded run from its bag and report whether the trajectory is identical.

    python scripts/replay.py runs/bag1                          # same configuration
    python scripts/replay.py runs/bag1 --set params:move.speed=0.11
    python scripts/replay.py runs/bag1 --hosting per-node       # same run, other hosting

The bag (from `bringup.py --record`) carries the configuration files, tree, strategy,
seed, duration and faults. `--set ROLE:field.path=value` changes one value of a recorded
file (roles: world, robot, params, and params0... for the files of the trees a tree is
built on). Exit status 0 when identical, 1 when the runs diverge (the first diverging
tick is printed), 2 for a bag or option that cannot be used.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))  # run from a checkout without installing

from experiment_harness.commands.replay import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
