#!/usr/bin/env python3
"""Run the Khepera simulator alone with a trivial wandering controller (see khepera_sim.cli)."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src"))

from khepera_sim.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
