#!/usr/bin/env python3
"""Automated development of a layer: search a strategy's parameters for viability
against its predecessor (Optuna), resumably, and report on seeds the search did not use.

    python scripts/tune.py foraging --strategy approach_general_feeder_position \\
        --params low_energy.threshold=1.5:1.9,turn_toward.gain=2:4 --budget 30
    python scripts/tune.py foraging --strategy structured_exploration \\
        --params structured_exploration.reach_distance=0.25:0.5 --budget 20 --worlds worlds/ --backend ray

Parameters are section.key of config/<tree>.yaml, each with a range low:high. A
candidate's score is its strategy's mean metric minus the predecessor's (as configured)
over --trials seeded trials (seeds --seed...) in every world of --worlds (default: the
default world). The study lives in --out/study.db: the same command again resumes it up
to --budget candidates. Writes to --out: best.yaml (the tuned values; config/ is never
changed), report.md and report.json (the best candidate, the strategy as configured and
the predecessor on --holdout held-back seeds after the search seeds), search.png.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))  # run from a checkout without installing

from experiment_harness.commands.tune import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
