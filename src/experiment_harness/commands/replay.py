"""Re-run a recorded run from its bag and report whether the trajectory is identical.

    python scripts/replay.py runs/bag1                          # same configuration
    python scripts/replay.py runs/bag1 --set params:move.speed=0.11
    python scripts/replay.py runs/bag1 --hosting per-node       # same run, other hosting

The bag (from `bringup.py --record`) carries the configuration files, tree, strategy,
seed, duration and faults. `--set ROLE:field.path=value` changes one value of a recorded
file (roles: world, robot, params, and params0... for the files of the trees a tree is
built on). Exit status 0 when identical, 1 when the runs diverge (the first diverging
tick is printed), 2 for a bag or option that cannot be used, 3 when the replay's own bag
could not be written (a full disk: nothing to compare).
"""
import argparse
import os
import shutil
import sys
import tempfile
from types import SimpleNamespace


os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bag", help="a rosbag2 directory written by bringup.py --record")
    parser.add_argument("--set", action="append", default=[], metavar="ROLE:FIELD=VALUE",
                        help="change one recorded configuration value (repeatable)")
    parser.add_argument("--hosting", choices=("single", "per-layer", "per-node"),
                        help="host the replay differently (default: as recorded)")
    parser.add_argument("--keep", metavar="DIR", help="keep the replay's own bag here")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))

    from recording.bagreader import load_run
    from experiment_harness import faults as fault_mod
    from experiment_harness import recording_setup
    from experiment_harness import replay
    from experiment_harness import runconfig
    from experiment_harness.session import Session

    work = tempfile.mkdtemp(prefix="replay_")
    try:
        try:
            recorded = replay.load(args.bag)
            changes = [replay.parse_set(s) for s in args.set]
            cfg, info = replay.rebuild(recorded.run_config, changes, directory=os.path.join(work, "config"))
        except (replay.ReplayError, runconfig.ConfigError) as err:
            print(f"replay: {err}", file=sys.stderr)
            return 2
        hosting = args.hosting or info.get("hosting", "single")
        faults = fault_mod.parse_all(info.get("faults") or [])
        out = args.keep or os.path.join(work, "bag")
        run_args = SimpleNamespace(tree=info["tree"], seed=int(info["seed"]), hosting=hosting, rate="max")
        box = {}

        def make_recorder(context):
            box["rec"] = recording_setup.recorder(out, cfg, run_args, info["strategy"], float(info["duration"]),
                                                  faults, context=context)
            return box["rec"]

        print(f"replay: {info['tree']}/{info['strategy']} seed {info['seed']}, {info['duration']:g} s, "
              f"hosting {hosting}" + (f", changed {' '.join(args.set)}" if args.set else ""), flush=True)
        session = Session(info["tree"], info["strategy"], cfg, hosting=hosting, rate="max",
                          duration=float(info["duration"]), seed=int(info["seed"]),
                          extra_nodes=[make_recorder], faults=faults)
        try:
            session.run_trial(stop_when=lambda: box["rec"].error is not None)
        finally:
            error = recording_setup.close(box["rec"])
            session.close()
        error = box["rec"].error or error
        if error is not None:   # a full disk: the replay's bag is incomplete, nothing to compare
            print(f"replay: {out}: {error.strerror or error}; the replay's bag could not be written",
                  file=sys.stderr)
            return 3
        replayed = load_run(out)
        diverged = replay.first_divergence(recorded, replayed)
        rec_hash, new_hash = replay.trajectory_hash(recorded), replay.trajectory_hash(replayed)
        if diverged is None and rec_hash == new_hash:
            print(f"identical: {len(next(iter(replayed.pose.values()))['ticks'])} ticks, "
                  f"trajectory sha256 {new_hash}")
            return 0
        if diverged is None:
            print(f"diverged: poses agree but the trajectory hashes differ ({rec_hash} vs {new_hash})")
        else:
            print(f"diverged at tick {diverged['tick']} (t = {diverged['time']} s) for {diverged['robot']}: "
                  f"recorded {diverged['recorded']} replayed {diverged['replayed']}")
        return 1
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
