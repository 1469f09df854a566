"""`python -m khepera_sim`: same as scripts/sim.py."""
import sys

from .cli import main

sys.exit(main())
