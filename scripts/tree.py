#!/usr/bin/env python3
"""`python scripts/tree.py --help`: the program is experiment_harness.commands.tree (installed: khepera-tree)."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))  # run from a checkout without installing

from experiment_harness.commands.tree import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
