#!/usr/bin/env python3
"""Rerun the paper's comparative experiments: every strategy of a tree, bottom-up, over
seeded trials, each compared with its predecessor (one-sided Welch t-test).

    python scripts/evaluate.py foraging                       # 4 strategies x 20 trials x 120 s
    python scripts/evaluate.py conflict --trials 5 --out runs/conflict-quick
    python scripts/evaluate.py foraging --strategies random_wandering,structured_exploration
    python scripts/evaluate.py foraging --duration 150 --horizons 90,100,110,120
    python scripts/evaluate.py foraging --worlds worlds/ --trials 10 --out runs/across
    python scripts/evaluate.py foraging --out runs/across --worlds worlds/ --trials 10 --resume
    python scripts/evaluate.py foraging --backend ray                # the same trials on a local Ray cluster
    python scripts/evaluate.py foraging --backend ray --address HEAD:6379 --jobs 16   # on a cluster

Writes to --out (default runs/<tree>-<date>): summary.json, table.md, trials.jsonl and the
figures (foraging: feeding_rates.png, paths.png; conflict: survival_times.png,
kaplan_meier.png, poses.png). Conflict survival times, some censored (the weak robot alive
at the end), are also compared by a one-sided log-rank test beside the paper's t-test; two
constant samples leave the t-test undefined ("n/a" with the reason, never 100%).
Foraging with --horizons: also horizons.md, the feeding rates of the same trials cut short
at each length (a count per trial is a step function of where the trial ends).
Trial i of every strategy uses seed --seed + i. Jobs run in parallel, each on its own
ROS domain, reusing their nodes across trials through the simulator's reset.

Across worlds: --worlds DIR runs the evaluation in every world file of DIR (*.yaml,
sorted), each world's outputs in --out/<file name>/, and writes worlds.json, worlds.md and
worlds.png: for each step of the tree, in how many worlds it holds at 95% and at 99%
(one-sided), and the means pooled over all worlds.

Nothing is lost: the output directory is checked before the first trial; trials.jsonl
(and poses.jsonl, their pose traces) grow by one line per trial as it ends, so a crash
or Ctrl-C keeps every trial done. --resume continues such a run in the same --out: it
skips the trials already in trials.jsonl, provided run.json shows the same configuration
(tree, duration, hosting, faults, the contents of every configuration file); without
--resume an --out holding trials.jsonl is refused.

Backends: jobs are local worker processes; with --backend ray each job is a Ray task
(docs/cluster.md), with the same results.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))  # run from a checkout without installing

from experiment_harness.commands.evaluate import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
