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
import argparse
import json
import os
import sys



def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bag", metavar="DIR", help="rosbag2 directory")
    parser.add_argument("--out", metavar="OUT", help="output directory (default DIR/analysis)")
    args = parser.parse_args(argv)
    if not os.path.isfile(os.path.join(args.bag, "metadata.yaml")):
        parser.error(f"{args.bag} is not a rosbag2 directory (no metadata.yaml)")
    from recording.analysis import analyze
    metrics = analyze(args.bag, args.out)
    out = args.out or os.path.join(args.bag, "analysis")
    for t in metrics["trials"]:
        line = (f"trial {t['trial']} (seed {t['seed']}, ticks {t['start_tick']}..{t['end_tick']},"
                f" {t['duration_s']:.1f} s): feedings in first 120 s {t['feedings_first_120s']}")
        if "survival_time_s" in t:
            line += (f"; weak robot {t['weak_robot']} survived {t['survival_time_s']:.1f} s"
                     + (" (censored)" if t["censored"] else ""))
        print(line)
    print(f"wrote plots, CSVs and metrics.json to {out}")
    print(json.dumps({"trials": len(metrics["trials"])}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
