"""Benchmark of the Ray backend: the same foraging trials on a local Ray cluster with one
worker and with two (issue 16: two local workers give about twice one worker's speed).

Runs `trials` trials of the top strategy (`duration` simulated seconds each: by default
the 120 s of evaluate.py's trials, since every job also pays its session's start-up once,
which short trials would make the larger part of the wall time) as one job, then as two
jobs, on one local cluster started beforehand, in single hosting (evaluate.py's default)
and in the plain loop (``--hosting plain``: the same trajectories without ROS;
`plain_trials` trials, more because each is shorter). Neither the cluster's start-up nor
that of its two worker processes is measured (`RayBackend.warm_up`). `speedup` is the
one-worker wall time over the two-worker one, measured in the same run (`plain_speedup`
the same in the plain loop). The same with the local backend (`local_speedup`,
`plain_local_speedup`) tells what the machine gives two jobs at the time: a single-hosting
trial keeps more than one core busy (the DDS threads, the noise thread), so two of them
cannot run twice as fast on 2 cores, whatever runs them; a plain trial is one thread. The
runs alternate between the backends (Ray one job, local one job, Ray two, local two), so
that a change in the machine's load falls on both alike. Every trajectory hash must agree
across all eight runs (`same_trajectories`: a plain trial gives single hosting's
trajectory).
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time

STRATEGY = "approach_general_feeder_position"


def _wall(backend, jobs: int, trials: int, duration: float, out: str, hosting: str):
    from .evaluation import Evaluation
    evaluation = Evaluation("foraging", [STRATEGY], trials, duration, 0, jobs, None, out, hosting=hosting,
                            backend=backend)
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


def _round(backend, trials: int, duration: float, tmp: str, hosting: str):
    """{(backend name, jobs): wall s} and the hashes of the four runs of one hosting."""
    walls, hashes = {}, []
    for jobs in (1, 2):
        for name, where in (("ray", backend), ("local", None)):
            out = os.path.join(tmp, f"{hosting}-{name}{jobs}")
            walls[name, jobs], h = _wall(where, jobs, trials, duration, out, hosting)
            hashes.append(h)
    return walls, hashes


def _figures(walls, prefix: str = "") -> dict:
    return {f"{prefix}wall_one_worker": round(walls["ray", 1], 1), f"{prefix}wall_two_workers": round(walls["ray", 2], 1),
            f"{prefix}speedup": round(walls["ray", 1] / walls["ray", 2], 2),
            f"{prefix}local_wall_one_job": round(walls["local", 1], 1),
            f"{prefix}local_wall_two_jobs": round(walls["local", 2], 1),
            f"{prefix}local_speedup": round(walls["local", 1] / walls["local", 2], 2)}


def run(trials: int = 4, duration: float = 120.0, plain_trials: int = 16) -> dict:
    from . import backends
    if not backends.ray_available():
        return {"skipped": "Ray is not installed (pip install .[ray])"}
    load0 = os.getloadavg()
    backend = backends.RayBackend(num_cpus=2)
    tmp = tempfile.mkdtemp(prefix="bench_ray_")
    try:
        backend.warm_up(2)
        single, single_hashes = _round(backend, trials, duration, tmp, "single")
        plain, plain_hashes = _round(backend, plain_trials, duration, tmp, "plain")
    finally:
        backend.close()
        shutil.rmtree(tmp, ignore_errors=True)
    shared = [{k: h[k] for k in sorted(single_hashes[0])} for h in single_hashes + plain_hashes]
    return {"trials": trials, "plain_trials": plain_trials, "duration": duration,
            **_figures(single), **_figures(plain, "plain_"),
            "same_trajectories": all(h == shared[0] for h in shared), "cpus": os.cpu_count(),
            "loadavg_before": [round(x, 2) for x in load0], "loadavg_after": [round(x, 2) for x in os.getloadavg()]}
