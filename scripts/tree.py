#!/usr/bin/env python3
"""Print a strategy tree (skills, supporting strategies, layers, inhibitions, shared schemas,
evaluation metric and the paper's figures) and optionally draw it.

    python scripts/tree.py foraging [--draw tree.png] [--graph STRATEGY [--graph-png FILE]]
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))  # run from a checkout without installing

from experiment_harness.commands.tree import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
