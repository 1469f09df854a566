"""Benchmark of the Ray backend: the same foraging trials on a local Ray cluster with one
worker and with two (issue 16: two local workers give about twice one worker's speed).

Each round runs `trials` trials of the top strategy (`duration` simulated seconds each)
as one job, then as two jobs, on one local cluster started beforehand (its start-up is
not measured); `speedup` is the one-worker wall time over the two-worker one, measured
in the same run. Every trajectory hash must agree between the two (`same_trajectories`).
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time

STRATEGY = "approach_general_feeder_position"


def _wall(backend, jobs: int, trials: int, duration: float, out: str):
    from .evaluation import Evaluation
    evaluation = Evaluation("foraging", [STRATEGY], trials, duration, 0, jobs, None, out, backend=backend)
    t0 = time.monotonic()
    try:
        evaluation.start()
        failed = evaluation.collect()
    finally:
        evaluation.stop()
    if failed or len(evaluation.lines) != trials:
        raise RuntimeError(f"{failed} job(s) failed; {len(evaluation.lines)} of {trials} trials")
    hashes = {r["seed"]: r["summary"]["trajectory_sha256"] for r in evaluation.lines}
    return time.monotonic() - t0, hashes


def run(trials: int = 4, duration: float = 60.0) -> dict:
    from . import backends
    if not backends.ray_available():
        return {"skipped": "Ray is not installed (pip install .[ray])"}
    backend = backends.RayBackend(num_cpus=2)
    tmp = tempfile.mkdtemp(prefix="bench_ray_")
    try:
        one, hashes_one = _wall(backend, 1, trials, duration, os.path.join(tmp, "one"))
        two, hashes_two = _wall(backend, 2, trials, duration, os.path.join(tmp, "two"))
    finally:
        backend.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return {"trials": trials, "duration": duration, "wall_one_worker": round(one, 1),
            "wall_two_workers": round(two, 1), "speedup": round(one / two, 2),
            "same_trajectories": hashes_one == hashes_two, "cpus": os.cpu_count(),
            "loadavg": [round(x, 2) for x in os.getloadavg()]}
