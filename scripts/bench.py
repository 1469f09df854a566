#!/usr/bin/env python3
"""Benchmarks (not tests): print real-time factors and per-tick costs.

    python scripts/bench.py sim   [--json FILE]   simulator alone, two robots, all sensors
    python scripts/bench.py graph [--json FILE]   20-schema graph, one process vs one per node
    python scripts/bench.py stack [--json FILE]   a foraging trial, without and with recording
                                                  (what --record costs a run: issue 6's measure)
    python scripts/bench.py record [--json FILE]  the recorder over DDS alone, on the bare
                                                  simulator and synthetic loops (no schema nodes)
    python scripts/bench.py codec [--json FILE]   the message encoder vs json.dumps, the encoder it
                                                  replaced and msgspec (same messages, same run)
    python scripts/bench.py ray   [--json FILE]   the same trials on a local Ray cluster, one worker vs two
                                                  (speedup: wall time ratio; needs the ray extra)
    python scripts/bench.py all   [--json FILE]

Each benchmark lives next to the code it measures (`<package>/bench.py`, function `run`
returning a dict); this script only dispatches and merges the JSON.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))  # run from a checkout without installing

from experiment_harness.commands.bench import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
