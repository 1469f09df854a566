#!/usr/bin/env python3
"""Analyse a recorded run from its bag alone (a directory written by scripts/record.py or
an embedded recording.Recorder).

    python scripts/analyze.py runs/r1                 # results into runs/r1/analysis/
    python scripts/analyze.py runs/r1 --out results/r1

Writes trajectory.png, energy.png, drive_timeline.png, activation_raster.png, pose.csv,
energy.csv, events.csv and metrics.json: per trial (/sim/trial start_tick; 64 ms ticks),
the feedings per robot in the first 120 s and, with two robots, the weak robot's survival
time (its death event, or censored at the trial's end). Prints a summary of the metrics.
A bag whose recorder was killed is read up to its last flushed chunk (or repair it first:
python scripts/record.py --reindex DIR).
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))  # run from a checkout without installing

from experiment_harness.commands.analyze import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
