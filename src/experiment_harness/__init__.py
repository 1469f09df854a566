"""Running and comparing strategies: sessions, seeded trials, evaluations, faults, replay.

This package serves the command-line scripts (`scripts/`); it knows the simulator, the
schema framework and the strategy trees, and is known by none of them.
"""
