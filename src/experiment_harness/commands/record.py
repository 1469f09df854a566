"""Record ROS 2 topics into a rosbag2 directory (MCAP or sqlite3), standalone.

    python scripts/record.py -o runs/r1 --all
    python scripts/record.py -o runs/r1 /clock /khepera1/pose /khepera1/energy /sim/events
    python scripts/record.py -o runs/r1 --analysis      # what scripts/analyze.py needs
    python scripts/record.py -o runs/r1 --all --storage sqlite3 --run-info info.json
    python scripts/record.py --reindex runs/r1        # repair the bag of a killed recorder

The bag is a genuine rosbag2 directory (metadata.yaml version 9 + one storage file), with
message definitions and RIHS01 type hashes of ROS 2 Jazzy: `ros2 bag info`, rosbags'
AnyReader and the mcap tools read it. Messages are recorded serialized (raw), not
deserialized. Topics are subscribed RELIABLE + TRANSIENT_LOCAL with a deep history
(matching the project's publishers; a topic with a volatile or best-effort publisher is
subscribed so that it still matches). Named topics are subscribed as soon as a publisher
of them appears; --all subscribes to every topic that appears (except /parameter_events).
In a schema run, prefer --analysis (or a list) to --all: the schema framework publishes an
activation/percept/suppression topic over DDS only while someone subscribes to it, so
--all makes the whole graph publish everything.

Log time of each message: the sim time of the newest stamp received (from /clock or a
message header), so the bag lines up with the simulation (--clock wall: system time of
reception). Run metadata: with --run-info FILE (JSON) or --config FILE ... --set KEY=VALUE,
the recorder stores it in metadata.yaml custom_data["run_config"] and publishes and records
it on the latched topic /run/config; without it, a /run/config published by another
process (e.g. a recorder embedded in bringup) is recorded with --all.

Stopping: SIGINT (Ctrl-C) or SIGTERM close the bag cleanly (summary, footer, final
metadata.yaml). After SIGKILL everything flushed so far (every --flush-period seconds)
is readable with a streaming MCAP reader; `--reindex DIR` rewrites it as a complete bag.

ROS_AUTOMATIC_DISCOVERY_RANGE defaults to LOCALHOST; set ROS_DOMAIN_ID to the run's.
Exit status: 0 ok, 2 bad arguments (existing output directory, unknown storage).
"""
import argparse
import json
import os
import signal
import sys
import time

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

STORAGES = ("mcap", "sqlite3")


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("topics", nargs="*", metavar="TOPIC",
                        help="topics to record; fnmatch patterns allowed ('/*/pose')")
    parser.add_argument("-o", "--output", metavar="DIR",
                        help="bag directory to create (must not exist)")
    parser.add_argument("-a", "--all", action="store_true", help="record every topic")
    parser.add_argument("--analysis", action="store_true",
                        help="record what scripts/analyze.py needs (pose, energy, injury, "
                             "cmd_vel, drive_in_control, activations, /clock, /sim/*, "
                             "/run/config): much cheaper than --all in a schema run")
    parser.add_argument("-s", "--storage", default="mcap",
                        help=f"storage plugin: {' or '.join(STORAGES)} (default mcap)")
    parser.add_argument("--clock", choices=("sim", "wall"), default="sim",
                        help="log time source (default sim: newest stamp received)")
    parser.add_argument("--exclude", action="append", default=None, metavar="REGEX",
                        help="with --all: skip topics matching REGEX (repeatable; "
                             "default ^/parameter_events$)")
    parser.add_argument("--run-info", metavar="FILE", help="JSON file with run metadata")
    parser.add_argument("--config", nargs="+", default=[], metavar="FILE",
                        help="configuration files whose contents go into the run metadata")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="extra run metadata field (repeatable), e.g. --set seed=3")
    parser.add_argument("--flush-period", type=float, default=0.5, metavar="S",
                        help="seconds between flushes to disk (default 0.5)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S wall seconds")
    parser.add_argument("--take", choices=("poll", "callback"), default="poll",
                        help=argparse.SUPPRESS)
    parser.add_argument("--reindex", metavar="DIR",
                        help="repair the bag DIR of a recorder that was killed, then exit")
    parser.add_argument("--no-backup", action="store_true",
                        help="with --reindex: do not keep the old file as *.truncated")
    args = parser.parse_args(argv)
    if args.reindex:
        return args
    if args.storage not in STORAGES:
        parser.error(f"unknown storage {args.storage!r}; valid storages: {', '.join(STORAGES)}")
    if not args.output:
        parser.error("-o/--output DIR is required")
    if os.path.exists(args.output):
        parser.error(f"output directory {args.output} exists already; refusing to overwrite "
                     "(choose a new directory)")
    if not args.topics and not args.all and not args.analysis:
        parser.error("give TOPIC ..., --analysis or --all")
    if args.all and (args.topics or args.analysis):
        parser.error("--all records everything: give no TOPIC and no --analysis with it")
    if args.analysis:
        from recording.recorder import ANALYSIS_TOPICS_WITH_ACTIVATION
        args.topics = list(args.topics) + list(ANALYSIS_TOPICS_WITH_ACTIVATION)
    return args


def build_run_info(args):
    from recording.recorder import run_info
    if not (args.run_info or args.config or args.set):
        return None
    fields = {}
    if args.run_info:
        with open(args.run_info) as f:
            fields.update(json.load(f))
    for item in args.set:
        key, _, value = item.partition("=")
        try:
            fields[key] = json.loads(value)
        except ValueError:
            fields[key] = value
    info = run_info(config_files=args.config, **fields)
    info.setdefault("recorder_command_line", list(sys.argv))
    return info


def main(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else argv)
    if args.reindex:
        from recording.repair import RepairError, reindex
        try:
            result = reindex(args.reindex, backup=not args.no_backup)
        except RepairError as err:
            print(f"record.py: {err}", file=sys.stderr)
            return 1
        except OSError as err:  # a full disk: the repair writes a complete copy beside the bag
            print(f"record.py: --reindex {args.reindex}: {err.strerror or err}; the repair writes a complete "
                  "copy of the bag, so it needs that much free space (or copy the bag elsewhere first); "
                  "the bag is unchanged", file=sys.stderr)
            return 1
        print(json.dumps(result, indent=1))
        return 0

    stop = {"signal": None}

    def on_signal(signum, _frame):
        stop["signal"] = signum            # the main loop closes the bag

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from recording.recorder import DEFAULT_EXCLUDE, Recorder, RecorderError
    from schema_nodes import middleware

    middleware.configure_process()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    except ImportError:  # pragma: no cover - older rclpy
        executor = rclpy.executors.SingleThreadedExecutor()
    try:
        rec = Recorder(args.output, topics=args.topics or None, all=args.all,
                       storage=args.storage, run_info=build_run_info(args), clock=args.clock,
                       flush_period=args.flush_period, take=args.take,
                       exclude=args.exclude if args.exclude is not None else DEFAULT_EXCLUDE)
    except RecorderError as err:
        print(f"record.py: {err}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    executor.add_node(rec)
    print(f"record.py: recording {'all topics' if args.all else ' '.join(args.topics)} "
          f"into {args.output} ({args.storage}); Ctrl-C to stop", flush=True)
    deadline = time.monotonic() + args.duration if args.duration else None
    try:
        while stop["signal"] is None and rec.error is None:
            executor.spin_once(timeout_sec=0.1)
            if deadline and time.monotonic() > deadline:
                break
    finally:
        error = rec.error
        try:
            rec.close()
        except OSError as err:       # the footer did not fit either: the bag keeps its flushed chunks
            error = error or err
        total = sum(rec.counts.values())
        print(f"record.py: closed {args.output}: {total} messages on "
              f"{len(rec.counts)} topics", flush=True)
        if rec.gaps:
            print(f"record.py: WARNING: messages lost before they reached the recorder "
                  f"(publisher sequence gaps): {rec.gaps}", file=sys.stderr, flush=True)
        executor.shutdown()
        rec.destroy_node()
        rclpy.try_shutdown()
    if error is not None:
        print(f"record.py: {args.output}: {error.strerror or error}; recording stopped. The bag holds what "
              f"was flushed before: `python scripts/record.py --reindex {args.output}` makes it a complete "
              f"bag once there is room", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
