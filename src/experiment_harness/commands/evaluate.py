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
import argparse
import os
import signal
import sys
import time


os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from experiment_harness.cli import SEED_MAX, positive_int, seconds as positive, seconds_list  # noqa: E402
from experiment_harness.cli import seed as seed_type  # noqa: E402
from strategy_trees.registry import BUILTIN  # noqa: E402


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("tree", help=f"a strategy tree: {', '.join(BUILTIN)}, an installed one, or a .py file")
    parser.add_argument("--trials", type=positive_int, help="trials per strategy (default: experiment_harness/experiments.yaml, 20)")
    parser.add_argument("--duration", type=positive, help="simulated seconds per trial (default: experiment_harness/experiments.yaml)")
    parser.add_argument("--seed", type=seed_type, default=0, help="seed of the first trial, 0 .. 2^63-1 (default 0)")
    parser.add_argument("--jobs", type=positive_int, default=2, help="parallel worker processes (default 2)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--world", metavar="FILE", help="world file replacing khepera_sim/defaults/world.yaml")
    where.add_argument("--worlds", metavar="DIR",
                       help="evaluate in every world file of DIR (*.yaml, sorted); writes worlds.json/.md/.png")
    parser.add_argument("--out", metavar="DIR", help="output directory (default runs/<tree>-<timestamp>)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the evaluation in --out: skip the trials its trials.jsonl holds "
                             "(same configuration only, see run.json)")
    parser.add_argument("--strategies", help="comma-separated subset (default: all, bottom-up)")
    parser.add_argument("--hosting", choices=("single", "per-layer", "per-node", "plain"), default="single",
                        help="how each worker hosts its schema nodes (default single); plain: no ROS at all, "
                             "the schemas settled in a plain loop against the simulator's world, with the "
                             "trajectories single hosting gives, about twice as fast (for screening; "
                             "no --fault)")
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
    return parser


def check_options(parser, args, settings) -> tuple[int, float]:
    """Trials and duration; refuses combinations that cannot work (argparse error, exit 2)."""
    trials = args.trials or settings["trials"]
    duration = args.duration or settings["duration"]
    if args.seed + trials - 1 > SEED_MAX:
        parser.error(f"--seed {args.seed}: the last trial's seed (--seed + trials - 1) passes 2^63 - 1")
    if args.worlds and args.degradation:
        parser.error("--worlds does not apply to --degradation")
    if args.resume and not args.out:
        parser.error("--resume needs the --out of the evaluation to continue")
    if args.hosting == "plain" and (args.fault or args.degradation):
        parser.error("--hosting plain has no nodes to fail: no --fault or --degradation with it")
    return trials, duration


def load_worlds(args, tree, strategies) -> list[tuple[str | None, dict]]:
    """(world file, loaded configuration) of every world of the run, each checked, before any trial."""
    from experiment_harness import across_worlds, runconfig
    from experiment_harness import faults as fault_mod

    files = across_worlds.world_files(args.worlds) if args.worlds else [args.world]
    loaded = []
    faults = fault_mod.parse_all(args.fault)
    for world in files:
        cfg = runconfig.load(args.tree, world_file=world)
        for s in strategies:
            try:
                fault_mod.validate(faults, runconfig.build_graphs(args.tree, s, cfg))
            except fault_mod.FaultSpecError as err:
                raise fault_mod.FaultSpecError(f"{err} (strategy {s}; pick strategies with --strategies)") from None
        loaded.append((world, cfg))
    return loaded


def main(argv=None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)

    from experiment_harness import experiments, outputs
    from experiment_harness import runconfig
    from experiment_harness import faults as fault_mod
    from strategy_trees.registry import UnknownTree, load_tree
    from strategy_trees.tree import TreeError

    try:
        tree = load_tree(args.tree)
        settings = experiments.settings(tree.name, tree)
        strategies = tree.names() if not args.strategies else [
            tree.strategy(s.strip()).name for s in args.strategies.split(",") if s.strip()]
        strategies = [s for s in tree.names() if s in strategies]  # bottom-up order
        trials, duration = check_options(parser, args, settings)
        worlds = load_worlds(args, tree, strategies)
        faults = fault_mod.parse_all(args.fault)
    except (UnknownTree, TreeError, runconfig.ConfigError, fault_mod.FaultSpecError) as err:
        print(f"evaluate: {err}", file=sys.stderr)
        return 2
    out = args.out or os.path.join("runs", f"{args.tree}-{time.strftime('%Y%m%d-%H%M%S')}")
    jobs = min(args.jobs, trials)
    if args.horizons and tree.metric != "feeding_rate":
        print("evaluate: --horizons applies to trees whose metric is a count per trial (feeding_rate)",
              file=sys.stderr)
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
        return degradation(args, tree, worlds[0][1], trials, duration, out, jobs, backend)

    from experiment_harness.across_worlds import world_name
    from experiment_harness.evaluation import Evaluation

    evaluations = []
    try:
        outputs.make_dir(out, "--out")
        for world, cfg in worlds:
            sub = os.path.join(out, world_name(world)) if args.worlds else out
            ev = Evaluation(args.tree, strategies, trials, duration, args.seed, jobs, world, sub,
                            hosting=args.hosting, faults=faults, horizons=args.horizons or (), resume=args.resume,
                            backend=backend)
            ev.prepare(cfg)  # every output checked (and resumed) before the first trial
            evaluations.append((ev, cfg))
    except outputs.OutputError as err:
        print(f"evaluate: {err}", file=sys.stderr)
        return 2

    status, done = 0, []
    for i, (ev, cfg) in enumerate(evaluations):
        label = args.tree if not args.worlds else f"{args.tree} {world_name(ev.world)} ({i + 1}/{len(evaluations)})"
        code = run_evaluation(ev, cfg, label, len(strategies) * trials, show_horizons=bool(args.horizons))
        if code == 130:
            return 130
        status = max(status, code)
        if ev.lines:
            done.append((ev, cfg))
    if args.worlds and done:
        write_across_worlds(tree, out, done)
    return status


def run_evaluation(ev, cfg, label: str, total: int, show_horizons: bool = False) -> int:
    """Run one prepared Evaluation with a progress bar, write its outputs and print its table.
    Returns 0, 1 (trials missing) or 130 (interrupted; the trials done are kept)."""
    from tqdm import tqdm

    from experiment_harness.evaluation import metric_of

    bar = tqdm(total=total, initial=ev.resumed, unit="trial", desc=label, dynamic_ncols=True)

    def progress(record):
        value = metric_of(ev.tree, record["summary"])
        bar.set_postfix_str(f"{record['strategy']} seed {record['seed']}: {value:g} "
                            f"(rtf {record['summary']['rtf']:.0f})")
        bar.update(1)

    def on_signal(signum, frame):
        raise KeyboardInterrupt

    ev.progress = progress
    signal.signal(signal.SIGTERM, on_signal)
    wall0 = time.monotonic()
    new_before = len(ev.lines)
    try:
        ev.start()
        failed = ev.collect()
    except KeyboardInterrupt:
        ev.stop()
        bar.close()
        print(f"evaluate: interrupted after {len(ev.lines)} of {total} trials; they are kept in "
              f"{ev.log.trials_path} (--resume --out {ev.out} continues)", file=sys.stderr)
        return 130
    finally:
        ev.stop()
        ev.log.close()
    bar.close()
    wall = time.monotonic() - wall0
    if failed or len(ev.lines) != total:
        for pid, lines in ev.stderr.items():
            if lines:
                print(f"--- worker {pid} ---\n{''.join(lines[-30:])}", file=sys.stderr)
        print(f"evaluate: {failed} worker(s) failed; {len(ev.lines)} of {total} trials done "
              f"(kept in {ev.log.trials_path}; --resume continues)", file=sys.stderr)
        if not ev.lines:
            return 1
    ev.write(cfg)
    ran = ev.lines[new_before:]
    sim_total = sum(r["summary"]["sim_time"] for r in ran)
    print(open(os.path.join(ev.out, "table.md")).read())
    if show_horizons:
        print(open(os.path.join(ev.out, "horizons.md")).read())
    resumed = f" ({ev.resumed} resumed from trials.jsonl)" if ev.resumed else ""
    print(f"{len(ran)} trials{resumed}, {sim_total:.0f} s simulated in {wall:.0f} s wall with {ev.jobs} jobs "
          f"(aggregate real-time factor {sim_total / max(wall, 1e-9):.1f}); results in {ev.out}/")
    return 0 if not failed and len(ev.lines) == total else 1


def write_across_worlds(tree, out: str, done) -> None:
    """worlds.json, worlds.md and worlds.png from the evaluations' summaries."""
    import json

    from experiment_harness import across_worlds, figures

    worlds = []
    for ev, _ in done:
        with open(os.path.join(ev.out, "summary.json")) as handle:
            worlds.append((across_worlds.world_name(ev.world), ev.world, json.load(handle)))
    doc = across_worlds.document(tree, worlds)
    with open(os.path.join(out, "worlds.json"), "w") as handle:
        json.dump(doc, handle, indent=2)
    text = across_worlds.markdown(doc)
    with open(os.path.join(out, "worlds.md"), "w") as handle:
        handle.write(text)
    figures.worlds_steps(doc, os.path.join(out, "worlds.png"))
    print(text)
    print(f"across {len(worlds)} worlds: {out}/worlds.json, worlds.md, worlds.png")


def degradation(args, tree, cfg, trials, duration, out, jobs, backend=None) -> int:
    """evaluate.py --degradation: one Evaluation per condition (strategy + single fault),
    each in out/conditions/NN (its trials.jsonl kept as it grows; --resume continues)."""
    from experiment_harness import faults as fault_mod
    from experiment_harness import outputs, runconfig
    from experiment_harness.evaluation import Evaluation, metric_of

    plan = fault_mod.degradation_plan(tree, lambda s: runconfig.build_graphs(args.tree, s, cfg))
    evaluations = []
    try:
        outputs.make_dir(out, "--out")
        for i, (label, strategy, faults) in enumerate(plan["conditions"]):
            ev = Evaluation(args.tree, [strategy], trials, duration, args.seed, jobs, args.world,
                            os.path.join(out, "conditions", f"{i:02d}"), hosting=args.hosting, faults=faults,
                            resume=args.resume, backend=backend)
            ev.prepare(cfg)
            evaluations.append((label, strategy, ev))
    except outputs.OutputError as err:
        print(f"evaluate: {err}", file=sys.stderr)
        return 2
    values = {}
    wall0 = time.monotonic()
    for label, strategy, ev in evaluations:
        signal.signal(signal.SIGTERM, lambda *a: (_ for _ in ()).throw(KeyboardInterrupt()))
        try:
            ev.start()
            failed = ev.collect()
        except KeyboardInterrupt:
            ev.stop()
            print(f"evaluate: interrupted; the trials done are kept under {out}/conditions "
                  "(--resume continues)", file=sys.stderr)
            return 130
        finally:
            ev.stop()
            ev.log.close()
        values[label] = [metric_of(args.tree, r["summary"]) for r in sorted(ev.lines, key=lambda r: r["seed"])]
        print(f"[{time.monotonic() - wall0:6.0f} s] {label:45s} {strategy:35s} feedings {values[label]}"
              + (f"  ({failed} worker(s) failed)" if failed else ""), flush=True)
    fault_mod.degradation_report(plan, values, out, trials, duration)
    print(open(os.path.join(out, "degradation.md")).read())
    print(f"results in {out}/ (degradation.json, degradation.md, degradation.png)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
