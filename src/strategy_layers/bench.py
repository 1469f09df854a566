"""Benchmark of the whole stack: a foraging trial's real-time factor, with and without
recording (issue 6: recording may cost at most 20% of the real-time factor).

Runs the top foraging strategy (simulator + every schema node, single-process hosting)
for `duration` simulated seconds per run, alternating runs without and with a recorder
of every topic `bringup.py --record` records, and reports the best of `repeats` each.
"""
from __future__ import annotations

import shutil
import tempfile
from types import SimpleNamespace


def _trial(cfg, duration: float, seed: int, bag: str | None) -> float:
    from . import recording_setup
    from .session import Session
    box = {}
    extra = []
    if bag:
        args = SimpleNamespace(tree="foraging", seed=seed, hosting="single", rate="max")

        def make(context):
            box["rec"] = recording_setup.recorder(bag, cfg, args, "approach_general_feeder_position",
                                                  duration, context=context)
            return box["rec"]
        extra.append(make)
    session = Session("foraging", "approach_general_feeder_position", cfg, duration=duration, seed=seed,
                      extra_nodes=extra)
    try:
        summary = session.run_trial()
    finally:
        if "rec" in box:
            box["rec"].close()
        session.close()
    return summary["rtf"]


def run(duration: float = 30.0, repeats: int = 2, seed: int = 1) -> dict:
    from . import runconfig
    cfg = runconfig.load("foraging")
    without, with_ = [], []
    for _ in range(repeats):
        without.append(_trial(cfg, duration, seed, None))
        tmp = tempfile.mkdtemp(prefix="bench_bag_")
        try:
            with_.append(_trial(cfg, duration, seed, tmp + "/bag"))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    best_without, best_with = max(without), max(with_)
    return {"rtf_without": round(best_without, 2), "rtf_with": round(best_with, 2),
            "cost": round(1.0 - best_with / best_without, 3), "duration": duration, "repeats": repeats}
