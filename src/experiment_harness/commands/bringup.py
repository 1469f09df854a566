"""Start the Khepera simulator and a strategy's controller, every schema a ROS 2 node.

    python scripts/bringup.py foraging                      # top strategy, real time, 120 s
    python scripts/bringup.py foraging --strategy random_wandering --rate max --summary run.json
    python scripts/bringup.py conflict --strategy reactive_yielding --hosting per-node

While it runs, a status line shows simulated time, energy, feedings and the drive in
control; Ctrl-C or SIGTERM stops every process it started and prints the summary.
Watch percepts from another shell with `ros2 topic echo /khepera1/position_sense/percept`
(same ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
"""
import argparse
import json
import os
import signal
import sys


os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from experiment_harness.cli import rate as parse_rate, seconds as positive  # noqa: E402
from experiment_harness.cli import seed as seed_type  # noqa: E402
from strategy_trees.registry import BUILTIN  # noqa: E402

HOSTING = ("single", "per-layer", "per-node")


def strategies_help() -> str:
    from strategy_trees.registry import available_trees, load_tree
    lines = ["strategies (bottom-up; default: the top one):"]
    for name in available_trees():
        try:
            lines.append(f"  {name}: {', '.join(load_tree(name).names())}")
        except Exception as err:  # noqa: BLE001 - a broken plug-in must not hide the others
            lines.append(f"  {name}: cannot be loaded ({err})")
    lines.append("TREE may also be a Python file that defines TREE (docs/tutorial.md).")
    return "\n".join(lines)


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, epilog=strategies_help(),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("tree", help=f"a strategy tree: {', '.join(BUILTIN)}, an installed one, or a .py file")
    parser.add_argument("--strategy", help="strategy to run (default: the tree's top strategy)")
    parser.add_argument("--seed", type=seed_type, default=0,
                        help="seed of the trial (start pose, noise), 0 .. 2^63-1; default 0")
    parser.add_argument("--rate", type=parse_rate, default=1.0,
                        help="1.0 = real time (default), 2.0 = twice as fast, 'max' = as fast as possible")
    parser.add_argument("--duration", type=positive,
                        help="simulated seconds (default: the tree's trial length, see experiment_harness/experiments.yaml)")
    parser.add_argument("--hosting", choices=HOSTING, default="single",
                        help="all schema nodes in this process (default), one process per layer, or per node")
    parser.add_argument("--world", metavar="FILE", help="world file replacing khepera_sim/defaults/world.yaml")
    parser.add_argument("--summary", metavar="FILE", help="write the run's summary JSON here at exit")
    parser.add_argument("--record", metavar="DIR",
                        help="record the run as a rosbag2 directory (MCAP): simulator topics, /clock, every "
                             "schema's activation and percept, suppression, drive in control, and the run's "
                             "configuration (for scripts/replay.py and scripts/analyze.py)")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage for --record")
    parser.add_argument("--quiet", action="store_true", help="no live status line")
    parser.add_argument("--teleop", action="store_true",
                        help="let a teleoperator drive: geometry_msgs/Twist on /<robot>/cmd_vel_teleop takes "
                             "priority over the controller for 0.5 s after each message (otherwise refused)")
    parser.add_argument("--fault", action="append", default=[], metavar="SPEC",
                        help="inject a fault (repeatable): kill:<schema>@<t>, blind:camera@<t>, "
                             "stuck:ir_<i>@<t>, noise:ir@<t>:x<k> (t = sim seconds since the trial start)")
    return parser


class Stop(Exception):
    """Raised from a signal handler to abandon the start-up (during the trial a flag is set)."""


def main(argv=None) -> int:
    args = make_parser().parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))

    from experiment_harness import experiments
    from experiment_harness.console import StatusLine
    from experiment_harness import runconfig
    from experiment_harness import faults as fault_mod
    from experiment_harness.monitor import ControlMonitor
    from experiment_harness.session import Session, TrialTimeout
    from strategy_trees.registry import UnknownTree, load_tree
    from strategy_trees.tree import TreeError

    try:
        tree = load_tree(args.tree)
        strategy = tree.strategy(args.strategy).name if args.strategy else tree.root.name
        cfg = runconfig.load(args.tree, world_file=args.world)
        duration = args.duration or experiments.settings(tree.name, tree)["duration"]
        faults = fault_mod.validate(fault_mod.parse_all(args.fault), runconfig.build_graphs(args.tree, strategy, cfg))
    except (UnknownTree, TreeError, runconfig.ConfigError, fault_mod.FaultSpecError) as err:
        print(f"bringup: {err}", file=sys.stderr)
        return 2

    from experiment_harness import outputs
    try:  # before the run: a result that cannot be written is refused now, not after the trial
        if args.summary:
            outputs.check_file(args.summary, "--summary")
        if args.record:
            outputs.check_new_dir(args.record, "--record")
    except outputs.OutputError as err:
        print(f"bringup: {err}", file=sys.stderr)
        return 2

    robots = [r["name"] for r in cfg["world"]["robots"][:tree.robots]]
    monitor = {}
    extra = []
    recorder = {}
    if args.record:
        from experiment_harness import recording_setup

        def make_recorder(context):
            recorder["node"] = recording_setup.recorder(args.record, cfg, args, strategy, duration, faults,
                                                        storage=args.storage, context=context)
            return recorder["node"]
        extra.append(make_recorder)

    def make_monitor(context):
        monitor["node"] = ControlMonitor(robots, context=context)
        return monitor["node"]

    # While the trial runs a signal only sets a flag that run_trial polls: an exception
    # raised there would come out of a node's callback (logged by rclpy as FATAL).
    stop = {"by": None, "raise": True}

    def on_signal(signum, frame):
        stop["by"] = signal.Signals(signum).name
        if stop["raise"]:
            raise Stop(stop["by"])

    status = 0
    session = None
    drive_ticks_complete = True
    reason = "finished"
    record_error = None  # the recording's OSError (full disk): the run stops, the summary is kept
    # Log lines (ours and the children's) are printed above the status line, never into it.
    line = None if args.quiet else StatusLine().__enter__()
    try:
        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        session = Session(args.tree, strategy, cfg, hosting=args.hosting, rate=args.rate, duration=duration,
                          seed=args.seed, extra_nodes=[*extra, make_monitor], record_poses=False, faults=faults,
                          teleop=args.teleop)
        if session.host.pids():
            # For supervisors and tests: every process this run started (stopped at exit).
            print(f"bringup: child pids {' '.join(map(str, session.host.pids()))}", flush=True)
        print(f"bringup: {args.tree}/{strategy}, seed {args.seed}, rate {args.rate}, {duration:g} s, "
              f"hosting {args.hosting}, {sum(g.schema_count() for g in session.graphs)} schema nodes, "
              f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}"
              + (f", faults {' '.join(f.spec for f in faults)}" if faults else ""), flush=True)
        show = None if line is None else (lambda s: line.show(status_text(s, monitor["node"])))
        stop["raise"] = False
        failed = (lambda: recorder["node"].error is not None) if args.record else (lambda: False)
        summary = session.run_trial(on_progress=show, stop_when=lambda: stop["by"] is not None or failed())
        if session.sim.finished:
            drive_ticks_complete = session.hear_out(monitor["node"], lambda: stop["by"] is not None or failed())
        if args.record and recorder["node"].error is not None:
            # the recorder's write failed (a full disk): stop here, keep the summary
            record_error, reason, status = recorder["node"].error, "recording failed", 1
        elif stop["by"] is not None:
            reason = f"stopped by {stop['by']}"
    except Stop as stopped:
        reason = f"stopped by {stopped}"
    except TrialTimeout as err:
        print(f"\nbringup: {err}", file=sys.stderr)
        reason, status = "timeout", 1
    except OSError as err:
        if not args.record:
            raise
        record_error = err  # the recorder's write failed (a full disk): stop here, keep the summary
        reason, status = "recording failed", 1
    except Exception as err:  # noqa: BLE001 - a child died or a node failed: report, clean up, fail
        from schema_nodes.hosting import ChildFailed
        if not isinstance(err, ChildFailed):
            raise
        print(f"\nbringup: {err}", file=sys.stderr)
        reason, status = "child failed", 1
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        summary = None
        if session is not None and session.sim is not None:
            summary = session.summary()
            summary["end"] = reason
            summary["drive_ticks"] = {r: dict(c) for r, c in monitor["node"].ticks.items()} if monitor else {}
            if not drive_ticks_complete:
                summary["drive_ticks_complete"] = False
        if recorder.get("node") is not None:  # before the nodes go: the bag is complete and readable
            close_error = recording_setup.close(recorder["node"])
            record_error = record_error or close_error
            if record_error is not None:
                reason, status = "recording failed", 1
        if session is not None and session.sim is not None:
            status = session.close() or status
        if line is not None:
            line.__exit__(None, None, None)      # after the children are gone: their last lines are shown
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if summary is not None:
        print_summary(summary)
        if args.summary:
            with open(args.summary, "w") as handle:
                json.dump(summary, handle, indent=2)
    if record_error is not None:
        print(f"bringup: --record {args.record}: {recording_setup.describe_failure(record_error, args.record)}",
              file=sys.stderr)
    return status


def status_text(session, monitor) -> str:
    stats = session.sim.stats()
    parts = [f"t={stats['trial_time']:6.1f}s"]
    for robot in stats["energy"]:
        drive = monitor.latest.get(robot) or "-"
        alive = "" if stats["alive"][robot] else " DEAD"
        parts.append(f"{robot}: energy {stats['energy'][robot]:.2f} feedings {stats['feedings'][robot]}"
                     f" injury {stats['injury'][robot]:.2f} [{drive}]{alive}")
    return "  ".join(parts)[:200]


def print_summary(summary: dict) -> None:
    print(f"{summary['tree']}/{summary['strategy']} seed {summary['seed']} ({summary['end']}): "
          f"{summary['sim_time']:.1f} s simulated in {summary['wall_time']:.1f} s (rtf {summary['rtf']:.1f})")
    for robot, r in summary["robots"].items():
        death = "alive" if r["alive"] else f"dead at {r['death_time']:.1f} s"
        print(f"  {robot}: feedings {r['feedings']}, energy {r['energy']:.2f}, injury {r['injury']:.2f}, {death}")
    if "survival_time" in summary:
        censored = " (censored: alive at the end)" if summary["censored"] else ""
        print(f"  survival time of the weak robot {summary['weak_robot']}: {summary['survival_time']:.1f} s{censored}")
    for robot, ticks in summary.get("drive_ticks", {}).items():
        total = sum(ticks.values()) or 1
        top = ", ".join(f"{d} {100 * n / total:.0f}%" for d, n in sorted(ticks.items(), key=lambda kv: -kv[1]))
        print(f"  {robot} drives in control: {top}")
    if summary.get("disturbed"):
        inter = summary["interference"]
        refused = ", ".join(f"{n} {kind}" for kind, n in inter["refused"].items() if n)
        teleop = ", ".join(f"{robot} {n} ticks" for robot, n in inter["teleop_ticks"].items() if n)
        print("  disturbed from outside the run: "
              + "; ".join(part for part in (f"refused {refused}" if refused else "",
                                            f"teleop drove {teleop}" if teleop else "") if part))
    print(f"  trajectory sha256 {summary['trajectory_sha256']}")
    if summary.get("degraded"):
        first = summary["degraded_by"][0]
        print(f"  DEGRADED: a last-resort timeout changed this run ({len(summary['degraded_by'])}x; first: "
              f"{first['node']} at tick {first['tick']}: {first['reason']})")


if __name__ == "__main__":
    sys.exit(main())
