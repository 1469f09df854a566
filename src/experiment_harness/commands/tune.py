"""Automated development of a layer: search a strategy's parameters for viability
against its predecessor (Optuna), resumably, and report on seeds the search did not use.

    python scripts/tune.py foraging --strategy approach_general_feeder_position \\
        --params low_energy.threshold=1.5:1.9,turn_toward.gain=2:4 --budget 30
    python scripts/tune.py foraging --strategy structured_exploration \\
        --params structured_exploration.reach_distance=0.25:0.5 --budget 20 --worlds worlds/ --backend ray

Parameters are section.key of the tree's parameter file, each with a range low:high. A
candidate's score is its strategy's mean metric minus the predecessor's (as configured)
over --trials seeded trials (seeds --seed...) in every world of --worlds (default: the
default world). The study lives in --out/study.db: the same command again resumes it up
to --budget candidates. Writes to --out: best.yaml (the tuned values; the parameter file is never
changed), report.md and report.json (the best candidate, the strategy as configured and
the predecessor on --holdout held-back seeds after the search seeds), search.png.
"""
import argparse
import os
import signal
import sys
import time


os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from experiment_harness.cli import positive_int, seconds  # noqa: E402
from strategy_trees.registry import BUILTIN  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("tree", help=f"a strategy tree: {', '.join(BUILTIN)}, an installed one, or a .py file")
    parser.add_argument("--strategy", required=True, help="the strategy whose parameters are searched")
    parser.add_argument("--params", required=True, metavar="NAME=LOW:HIGH,...",
                        help="parameters (section.key of the tree's parameter file) and their ranges")
    parser.add_argument("--budget", type=positive_int, required=True, help="candidates in the study, at least 1 (a rerun resumes)")
    parser.add_argument("--worlds", metavar="DIR", help="world files (*.yaml) to score in (default: the default world)")
    parser.add_argument("--trials", type=positive_int, default=10, help="search trials per world and candidate (10)")
    parser.add_argument("--holdout", type=positive_int, help="held-back trials per world for the report "
                                                              "(default: --trials)")
    parser.add_argument("--duration", type=seconds, help="simulated seconds per trial (default: experiment_harness/experiments.yaml)")
    parser.add_argument("--seed", type=int, default=0, help="first search seed (held-back seeds follow the search's)")
    parser.add_argument("--jobs", type=positive_int, default=2, help="parallel jobs per evaluation (default 2)")
    parser.add_argument("--hosting", choices=("single", "per-layer", "per-node", "plain"), default="single",
                        help="how the trials host their schemas (default single); plain: no ROS, the same "
                             "trials in about half the time (evaluate.py --hosting plain)")
    parser.add_argument("--backend", choices=("local", "ray"), default="local", help="where the jobs run")
    parser.add_argument("--address", metavar="HOST:PORT", help="--backend ray: join this cluster")
    parser.add_argument("--out", metavar="DIR", help="study and report directory (default runs/tune-<tree>-<strategy>)")
    args = parser.parse_args(argv)

    from tqdm import tqdm

    from experiment_harness import backends, experiments, runconfig, tuning
    from strategy_trees.composition import effective_params
    from strategy_trees.registry import UnknownTree, load_tree
    from strategy_trees.tree import TreeError

    try:
        tree = load_tree(args.tree)
        out = args.out or os.path.join("runs", f"tune-{tree.name}-{args.strategy}")
        strategy = tree.strategy(args.strategy).name
        duration = args.duration or experiments.settings(tree.name, tree)["duration"]
        base = effective_params(tree, runconfig.load(args.tree))
        ranges = tuning.parse_params(args.params, base)
        worlds = tuning.world_files(args.worlds)
        for world in worlds:
            runconfig.load(args.tree, world_file=world)
        backend = backends.make(args.backend, args.address, args.jobs)
        search = tuning.Search(args.tree, strategy, ranges, args.budget, worlds, args.trials,
                               args.holdout or args.trials, duration, args.seed, args.jobs, out, backend=backend,
                               log=lambda text: tqdm.write(text, file=sys.stderr), hosting=args.hosting)
    except (UnknownTree, TreeError, runconfig.ConfigError, tuning.TuneError, backends.BackendError) as err:
        print(f"tune: {err}", file=sys.stderr)
        return 2

    signal.signal(signal.SIGTERM, lambda *a: (_ for _ in ()).throw(KeyboardInterrupt()))
    done = len(search.completed())
    if done:
        print(f"tune: resuming {out}/study.db: {done} of {args.budget} candidates done", file=sys.stderr)
    wall0 = time.monotonic()
    bar = tqdm(total=args.budget, initial=min(done, args.budget), unit="candidate", desc=f"{strategy}",
               dynamic_ncols=True)

    def progress(number, params, score):
        best = search.study.best_value
        bar.set_postfix_str(f"trial {number}: {score:+.3f} (best {best:+.3f})")
        bar.update(1)

    try:
        search.run(progress)
        bar.close()
        doc = search.report()
    except KeyboardInterrupt:
        bar.close()
        print(f"tune: interrupted; the study in {out}/study.db resumes with the same command", file=sys.stderr)
        return 130
    except RuntimeError as err:
        bar.close()
        print(f"tune: {err}", file=sys.stderr)
        return 1
    print(open(os.path.join(out, "report.md")).read())
    print(f"{doc['completed']} candidates; {time.monotonic() - wall0:.0f} s wall; results in {out}/ "
          f"(best.yaml, report.md, report.json, search.png, study.db)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
