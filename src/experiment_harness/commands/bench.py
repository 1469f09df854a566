"""Benchmarks (not tests): print real-time factors and per-tick costs.

    python scripts/bench.py sim   [--json FILE]   simulator alone, two robots, all sensors
    python scripts/bench.py graph [--json FILE]   20-schema graph, one process vs one per node
    python scripts/bench.py stack [--json FILE]   a foraging trial, without and with recording
                                                  (what --record costs a run: issue 6's measure),
                                                  and its floor with no ROS (single_over_floor)
    python scripts/bench.py stack --hosting per-node|per-layer
                                                  the same trial in that hosting beside single
                                                  hosting, round by round (rtf_per_node, ...),
                                                  and the CPU per tick of all its processes
                                                  with the rtf that CPU allows (rtf_cpu_bound_*),
                                                  the DDS deliveries per tick its schema processes
                                                  took and what they cost at the rate of a ring
                                                  of as many processes (see `dds`)
    python scripts/bench.py record [--json FILE]  the recorder over DDS alone, on the bare
                                                  simulator and synthetic loops (no schema nodes)
    python scripts/bench.py codec [--json FILE]   the message encoder vs json.dumps, bare orjson
                                                  and msgspec (same messages, same run)
    python scripts/bench.py dds   [--json FILE]   CPU per DDS delivery round rings of 2, 8 and 26
                                                  processes (one at a time and in bursts of 2)
    python scripts/bench.py ray   [--json FILE]   the same trials on a local Ray cluster, one worker vs two
                                                  (speedup: wall time ratio; needs the ray extra)
    python scripts/bench.py all   [--json FILE]

--repeats N and --duration S override a benchmark's rounds and trial length where it has them.
Each benchmark lives next to the code it measures (`<package>/bench.py`, function `run`
returning a dict); this script only dispatches and merges the JSON.
"""
import argparse
import importlib
import inspect
import json
import os
import sys


BENCHES = {
    "sim": "khepera_sim.bench",
    "graph": "schema_nodes.bench",
    "stack": "experiment_harness.bench",
    "record": "recording.bench",
    "codec": "schema_nodes.codec_bench",
    "dds": "schema_nodes.dds_bench",
    "ray": "experiment_harness.bench_ray",
}


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return value


def _positive_float(text: str) -> float:
    value = float(text)
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _options(run, args) -> dict:
    """The options given on the command line that ``run`` takes."""
    params = inspect.signature(run).parameters
    given = {"repeats": args.repeats, "duration": args.duration}
    return {k: v for k, v in given.items() if v is not None and k in params}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("which", choices=sorted(BENCHES) + ["all"], help="which benchmark to run")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON to FILE")
    parser.add_argument("--repeats", type=_positive_int, metavar="N",
                        help="rounds per benchmark (default: each benchmark's own)")
    parser.add_argument("--duration", type=_positive_float, metavar="S",
                        help="simulated seconds per trial where a benchmark takes it (stack, ray)")
    parser.add_argument("--hosting", choices=("per-node", "per-layer"),
                        help="stack only: measure this multi-process hosting beside single hosting "
                             "instead of the recording cost")
    args = parser.parse_args(argv)
    if args.hosting and args.which != "stack":
        parser.error("--hosting applies to the stack benchmark only")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    names = sorted(BENCHES) if args.which == "all" else [args.which]
    results = {}
    for name in names:
        module = importlib.import_module(BENCHES[name])
        if args.hosting:
            results[name] = module.run_hosting(args.hosting, **_options(module.run_hosting, args))
        else:
            results[name] = module.run(**_options(module.run, args))
        print(f"{name}: {json.dumps(results[name])}", flush=True)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(results, handle, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
