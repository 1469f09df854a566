#!/usr/bin/env python3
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
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))  # run from a checkout without installing

from experiment_harness.commands.record import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
