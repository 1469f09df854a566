#!/usr/bin/env python3
"""Rerun the paper's comparative experiments: every strategy of a tree, bottom-up, over
seeded trials, each compared with its predecessor (one-sided Welch t-test).

    python scripts/evaluate.py foraging                       # 4 strategies x 20 trials x 120 s
    python scripts/evaluate.py conflict --trials 5 --out runs/conflict-quick
    python scripts/evaluate.py foraging --strategies random_wandering,structured_exploration
    python scripts/evaluate.py foraging --duration 150 --horizons 90,100,110,120
    python scripts/evaluate.py foraging --backend ray                # the same trials on a local Ray cluster
    python scripts/evaluate.py foraging --backend ray --address HEAD:6379 --jobs 16   # on a cluster

Writes to --out (default runs/<tree>-<date>): summary.json, table.md, trials.jsonl and the
figures (foraging: feeding_rates.png, paths.png; conflict: survival_times.png, poses.png).
Foraging with --horizons: also horizons.md, the feeding rates of the same trials cut short
at each length (a count per trial is a step function of where the trial ends).
Trial i of every strategy uses seed --seed + i. Jobs run in parallel, each on its own
ROS domain, reusing their nodes across trials through the simulator's reset; with
--backend ray each job is a Ray task (docs/cluster.md), with the same results.
"""
import argparse
import os
import signal
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))  # run from a checkout without installing

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from experiment_harness.cli import positive_int, seconds as positive, seconds_list  # noqa: E402
from strategy_trees.registry import TREES, tree_module  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("tree", choices=list(TREES))
    parser.add_argument("--trials", type=positive_int, help="trials per strategy (default: config/experiments.yaml, 20)")
    parser.add_argument("--duration", type=positive, help="simulated seconds per trial (default: config/experiments.yaml)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first trial (default 0)")
    parser.add_argument("--jobs", type=positive_int, default=2, help="parallel worker processes (default 2)")
    parser.add_argument("--world", metavar="FILE", help="world file replacing config/world.yaml")
    parser.add_argument("--out", metavar="DIR", help="output directory (default runs/<tree>-<timestamp>)")
    parser.add_argument("--strategies", help="comma-separated subset (default: all, bottom-up)")
    parser.add_argument("--hosting", choices=("single", "per-layer", "per-node"), default="single",
                        help="how each worker hosts its schema nodes (default single)")
    parser.add_argument("--fault", action="append", default=[], metavar="SPEC",
                        help="inject a fault into every trial (repeatable): kill:<schema>@<t>, blind:camera@<t>, "
                             "stuck:ir_<i>@<t>, noise:ir@<t>:x<k>")
    parser.add_argument("--horizons", type=seconds_list, metavar="S,S,...",
                        help="foraging: also the feeding rates within the first S seconds of the same trials "
                             "(each S at most --duration); writes horizons.md")
    parser.add_argument("--backend", choices=("local", "ray"), default="local",
                        help="where the jobs run: child processes here (default) or Ray tasks "
                             "(optional extra: pip install .[ray])")
    parser.add_argument("--address", metavar="HOST:PORT",
                        help="--backend ray: join this Ray cluster (default: start a local one on 127.0.0.1)")
    parser.add_argument("--degradation", action="store_true",
                        help="the top strategy under single faults vs the lower strategies without the failed part; "
                             "writes degradation.json/.md/.png")
    args = parser.parse_args(argv)

    from tqdm import tqdm

    from experiment_harness import experiments
    from experiment_harness import runconfig
    from experiment_harness import faults as fault_mod
    from experiment_harness.evaluation import Evaluation, metric_of
    from strategy_trees.tree import TreeError

    module = tree_module(args.tree)
    tree = module.TREE
    try:
        settings = experiments.load()[args.tree]
        strategies = tree.names() if not args.strategies else [
            tree.strategy(s.strip()).name for s in args.strategies.split(",") if s.strip()]
        strategies = [s for s in tree.names() if s in strategies]  # bottom-up order
        cfg = runconfig.load(args.tree, world_file=args.world)
        faults = fault_mod.parse_all(args.fault)
        for s in strategies:
            try:
                fault_mod.validate(faults, runconfig.build_graphs(args.tree, s, cfg))
            except fault_mod.FaultSpecError as err:
                raise fault_mod.FaultSpecError(f"{err} (strategy {s}; pick strategies with --strategies)") from None
    except (TreeError, runconfig.ConfigError, fault_mod.FaultSpecError) as err:
        print(f"evaluate: {err}", file=sys.stderr)
        return 2
    trials = args.trials or settings["trials"]
    duration = args.duration or settings["duration"]
    out = args.out or os.path.join("runs", f"{args.tree}-{time.strftime('%Y%m%d-%H%M%S')}")
    jobs = min(args.jobs, trials)
    if args.horizons and args.tree != "foraging":
        print("evaluate: --horizons applies to the foraging tree (a count per trial)", file=sys.stderr)
        return 2
    if args.horizons and args.degradation:
        print("evaluate: --horizons does not apply to --degradation", file=sys.stderr)
        return 2
    if args.horizons and max(args.horizons) > duration:
        print(f"evaluate: --horizons: {max(args.horizons):g} s is longer than the trials ({duration:g} s)",
              file=sys.stderr)
        return 2
    from experiment_harness import backends
    try:  # Ray leaves its cluster (a local one stops) when this process exits
        backend = backends.make(args.backend, args.address, jobs)
    except backends.BackendError as err:
        print(f"evaluate: {err}", file=sys.stderr)
        return 2
    if args.degradation:
        return degradation(args, tree, cfg, trials, duration, out, jobs, backend)

    total = trials * len(strategies)
    bar = tqdm(total=total, unit="trial", desc=f"{args.tree}", dynamic_ncols=True)

    def progress(record):
        value = metric_of(args.tree, record["summary"])
        bar.set_postfix_str(f"{record['strategy']} seed {record['seed']}: {value:g} "
                            f"(rtf {record['summary']['rtf']:.0f})")
        bar.update(1)

    evaluation = Evaluation(args.tree, strategies, trials, duration, args.seed, jobs, args.world, out,
                            hosting=args.hosting, progress=progress, faults=faults, horizons=args.horizons or (),
                            backend=backend)

    def on_signal(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_signal)
    wall0 = time.monotonic()
    try:
        evaluation.start()
        failed = evaluation.collect()
    except KeyboardInterrupt:
        evaluation.stop()
        bar.close()
        print(f"evaluate: interrupted after {len(evaluation.lines)} of {total} trials; nothing written",
              file=sys.stderr)
        return 130
    finally:
        evaluation.stop()
    bar.close()
    wall = time.monotonic() - wall0
    if failed or len(evaluation.lines) != total:
        for pid, lines in evaluation.stderr.items():
            if lines:
                print(f"--- worker {pid} ---\n{''.join(lines[-30:])}", file=sys.stderr)
        print(f"evaluate: {failed} worker(s) failed; {len(evaluation.lines)} of {total} trials done", file=sys.stderr)
        if not evaluation.lines:
            return 1
    summary = evaluation.write(cfg)
    sim_total = sum(r["summary"]["sim_time"] for r in evaluation.lines)
    print(open(os.path.join(out, "table.md")).read())
    if args.horizons:
        print(open(os.path.join(out, "horizons.md")).read())
    print(f"{len(evaluation.lines)} trials, {sim_total:.0f} s simulated in {wall:.0f} s wall with {jobs} jobs "
          f"(aggregate real-time factor {sim_total / wall:.1f}); results in {out}/")
    return 0 if not failed and len(evaluation.lines) == total else 1


def degradation(args, tree, cfg, trials, duration, out, jobs, backend=None) -> int:
    """evaluate.py --degradation: one Evaluation per condition (strategy + single fault)."""
    from experiment_harness import faults as fault_mod
    from experiment_harness import runconfig
    from experiment_harness.evaluation import Evaluation, metric_of

    plan = fault_mod.degradation_plan(tree, lambda s: runconfig.build_graphs(args.tree, s, cfg))
    values = {}
    wall0 = time.monotonic()
    for i, (label, strategy, faults) in enumerate(plan["conditions"]):
        ev = Evaluation(args.tree, [strategy], trials, duration, args.seed, jobs, args.world,
                        os.path.join(out, "conditions", f"{i:02d}"), hosting=args.hosting, faults=faults,
                        backend=backend)
        signal.signal(signal.SIGTERM, lambda *a: (_ for _ in ()).throw(KeyboardInterrupt()))
        try:
            ev.start()
            failed = ev.collect()
        except KeyboardInterrupt:
            ev.stop()
            print("evaluate: interrupted; nothing written", file=sys.stderr)
            return 130
        finally:
            ev.stop()
        values[label] = [metric_of(args.tree, r["summary"]) for r in sorted(ev.lines, key=lambda r: r["seed"])]
        print(f"[{time.monotonic() - wall0:6.0f} s] {label:45s} {strategy:35s} feedings {values[label]}"
              + (f"  ({failed} worker(s) failed)" if failed else ""), flush=True)
    fault_mod.degradation_report(plan, values, out, trials, duration)
    print(open(os.path.join(out, "degradation.md")).read())
    print(f"results in {out}/ (degradation.json, degradation.md, degradation.png)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
