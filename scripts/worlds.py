#!/usr/bin/env python3
"""Write a reproducible family of valid world files (see khepera_sim.worldgen, docs/worlds.md)."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "src"))

from khepera_sim.worldgen import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
