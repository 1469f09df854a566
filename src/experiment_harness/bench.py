"""Benchmark of the whole stack: a foraging trial's real-time factor, with and without
recording (issue 6: recording may cost at most 20% of the real-time factor), and beside
it the floor: the same trial with no ROS at all (experiment_harness.floor, the schemas
settled in a plain loop against the simulator's World; issue 16: single hosting within
2x of it).

Runs the top foraging strategy (simulator + every schema node, single-process hosting)
for `duration` simulated seconds per run (default 120 s: a trial of the evaluation, what
`bringup.py foraging --record` records by default), in rounds of one run without
recording, one of the floor, one with the recorder `bringup.py --record` embeds (every topic it records;
schema and simulator sensor topics from the in-process taps) and - for comparison - one
with the same recorder taking everything over DDS (``local_taps=False``). The cost is
the median over the rounds of each round's cost (see `run`).
"""
from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import time
from types import SimpleNamespace

from schema_nodes import host
from schema_nodes.hosting import process_cpu

STEADY_FROM = 20        # ticks: the steady-state per-tick costs leave out the start-up


class _Clock:
    """Wall and CPU time at every simulator tick (for the steady-state per-tick cost);
    with `pids` (a callable giving the child processes) also the children's CPU time at
    the STEADY_FROM-th tick, read again by `tree_cpu_per_tick` once the trial is over."""

    def __init__(self, pids=None):
        self.first = self.last = None
        self.ticks = 0
        self.pids = pids
        self.tree_first = None

    def __call__(self, world) -> None:
        self.ticks += 1
        if self.ticks == STEADY_FROM:
            self.first = (time.perf_counter(), time.process_time(), time.thread_time(), self.ticks)
            if self.pids is not None:
                self.tree_first = time.process_time() + process_cpu(self.pids())
        self.last = (time.perf_counter(), time.process_time(), time.thread_time(), self.ticks)

    def tree_cpu_per_tick(self) -> float:
        """CPU s per tick of this process and its children after the first STEADY_FROM
        ticks (call right after the trial: what follows its last tick is counted too)."""
        now = time.process_time() + process_cpu(self.pids())
        return (now - self.tree_first) / (self.last[3] - self.first[3])

    def per_tick(self):
        """(wall s, process CPU s, main-thread CPU s) per tick after the first STEADY_FROM ticks."""
        n = self.last[3] - self.first[3]
        return tuple((self.last[i] - self.first[i]) / n for i in range(3))


def _trial(cfg, duration: float, seed: int, bag: str | None, local_taps: bool = True,
           hosting: str = "single") -> dict:
    from . import recording_setup
    from .session import Session
    box = {}
    extra = []
    if bag:
        args = SimpleNamespace(tree="foraging", seed=seed, hosting="single", rate="max")

        def make(context):
            box["rec"] = recording_setup.recorder(bag, cfg, args, "approach_general_feeder_position",
                                                  duration, context=context, local_taps=local_taps)
            return box["rec"]
        extra.append(make)
    with _schema_counts(hosting) as counts:
        session = Session("foraging", "approach_general_feeder_position", cfg, duration=duration, seed=seed,
                          extra_nodes=extra, hosting=hosting)
        clock = _Clock(session.host.pids)
        session.sim.on_tick.append(clock)
        try:
            cpu0 = time.process_time()
            summary = session.run_trial()
            cpu = time.process_time() - cpu0
            tree_tick = clock.tree_cpu_per_tick()
            wall_tick, cpu_tick, thread_tick = clock.per_tick()
        finally:
            if "rec" in box:
                box["rec"].close()
            session.close()              # its schema processes end: they write their counts
        taken = _read_counts(counts) if counts else {}
    return {**taken, "ticks": clock.ticks, "rtf": summary["rtf"], "cpu_rtf": summary["sim_time"] / cpu,
            "wall_tick": wall_tick, "cpu_tick": cpu_tick, "thread_tick": thread_tick, "tree_cpu_tick": tree_tick,
            "sha": summary["trajectory_sha256"],
            "timeouts": summary["command_timeouts"], "degraded": summary["degraded"],
            "messages": sum(box["rec"].counts.values()) if "rec" in box else 0}


@contextlib.contextmanager
def _schema_counts(hosting: str):
    """A folder the schema processes started meanwhile write their DDS counts to
    (schema_nodes.host.write_counts; they inherit the variable), or None in single hosting."""
    if hosting == "single":
        yield None
        return
    with tempfile.TemporaryDirectory(prefix="khepera-counts-") as folder:
        os.environ[host.COUNTS_VARIABLE] = folder
        try:
            yield folder
        finally:
            os.environ.pop(host.COUNTS_VARIABLE, None)


def _read_counts(folder: str) -> dict:
    """The schema processes' counts in ``folder``, summed."""
    total = {"processes": 0, "dds_heard": 0, "clock_subscriptions": 0}
    for name in os.listdir(folder):
        with open(os.path.join(folder, name)) as handle:
            counts = json.load(handle)
        total["processes"] += 1
        total["dds_heard"] += counts["dds_heard"]
        total["clock_subscriptions"] += counts["clock_subscriptions"]
    return total


def _floor(cfg, duration: float, seed: int) -> dict:
    from .floor import PlainTrial
    cpu0 = time.process_time()
    summary = PlainTrial("foraging", "approach_general_feeder_position", cfg, duration=duration, seed=seed).run()
    cpu = time.process_time() - cpu0
    return {"rtf": summary["rtf"], "cpu_rtf": summary["sim_time"] / cpu, "wall_tick": summary["wall_time"] / summary["ticks"],
            "cpu_tick": cpu / summary["ticks"], "sha": summary["trajectory_sha256"]}


def run(duration: float = 120.0, repeats: int = 7, seed: int = 1, dds: bool = True) -> dict:
    """``repeats`` rounds of one run per mode, one after the other. ``cost``: the median
    over the rounds of 1 - RTF with / RTF without (``cost_pairs``: each round's, sorted):
    runs seconds apart are compared, as the machine's speed drifts between rounds.
    Best of the rounds per mode: ``rtf_*`` (simulated s / wall s of the trial, start-up
    included: the issue's measure), ``cpu_rtf_*`` (the same from process CPU time, less
    sensitive to load), ``cost_best``/``cpu_cost`` = 1 - best with / best without,
    and the steady-state recording cost per tick in microseconds (``tick_us``: wall,
    ``tick_cpu_us``: CPU). ``dds``: also run the all-over-DDS recorder (``dds_*``).
    ``floor_*``: the same trial with no ROS (best of the rounds): ``floor_rtf``,
    ``floor_ms_per_tick`` beside ``single_rtf``, ``single_ms_per_tick`` (single hosting
    without recording, steady state), and ``single_over_floor`` = ms per tick single /
    floor (each round's ratio, median; ``single_over_floor_cpu``: the same from process CPU
    time per tick; ``floor_same_trajectory``: the floor's hash is single hosting's)."""
    from . import runconfig
    cfg = runconfig.load("foraging")
    modes = {"without": None, "with": True}
    if dds:
        modes["dds"] = False
    runs = {m: [] for m in modes}
    _trial(cfg, 3.0, seed, None)                          # warm-up: imports, caches
    floors = []
    for _ in range(repeats):
        floors.append(_floor(cfg, duration, seed))
        for mode, taps in modes.items():
            if taps is None:
                runs[mode].append(_trial(cfg, duration, seed, None))
                continue
            tmp = tempfile.mkdtemp(prefix="bench_bag_")
            try:
                runs[mode].append(_trial(cfg, duration, seed, tmp + "/bag", local_taps=taps))
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
    best = {m: {"rtf": max(r["rtf"] for r in rs), "cpu_rtf": max(r["cpu_rtf"] for r in rs),
                "wall_tick": min(r["wall_tick"] for r in rs), "cpu_tick": min(r["cpu_tick"] for r in rs),
                "thread_tick": min(r["thread_tick"] for r in rs)}
            for m, rs in runs.items()}
    base = best["without"]
    out = {"duration": duration, "repeats": repeats, "loadavg": [round(x, 2) for x in os.getloadavg()],
           # the same trajectory in every run, unless a command timed out (a loaded machine)
           "same_trajectory": len({r["sha"] for rs in runs.values() for r in rs}) == 1,
           "command_timeouts": sum(sum(r["timeouts"].values()) if isinstance(r["timeouts"], dict)
                                   else r["timeouts"] for rs in runs.values() for r in rs),
           "messages_per_tick": round(runs["with"][0]["messages"] / (duration / cfg["robot"]["tick_period"]), 1),
           "tick_us_without": round(base["wall_tick"] * 1e6), "tick_cpu_us_without": round(base["cpu_tick"] * 1e6),
           "tick_thread_us_without": round(base["thread_tick"] * 1e6)}
    for mode in modes:
        if mode == "without":
            continue
        b = best[mode]
        key = "" if mode == "with" else mode + "_"
        out.update({
            f"{key}rtf_without" if key else "rtf_without": round(base["rtf"], 2),
            f"{key}rtf_with": round(b["rtf"], 2),
            f"{key}cost_best": round(1.0 - b["rtf"] / base["rtf"], 3),
            f"{key}cpu_rtf_with": round(b["cpu_rtf"], 2),
            f"{key}cpu_cost": round(1.0 - b["cpu_rtf"] / base["cpu_rtf"], 3),
            f"{key}tick_us": round((b["wall_tick"] - base["wall_tick"]) * 1e6),
            f"{key}tick_cpu_us": round((b["cpu_tick"] - base["cpu_tick"]) * 1e6),
            f"{key}tick_thread_us": round((b["thread_tick"] - base["thread_tick"]) * 1e6),
        })
        # Each repeat runs the modes one after the other: the cost within a repeat compares
        # runs seconds apart (this machine's speed drifts by 10-15% from minute to minute).
        pairs = sorted(1.0 - rec["rtf"] / plain["rtf"] for rec, plain in zip(runs[mode], runs["without"]))
        out[f"{key}cost_pairs"] = [round(c, 3) for c in pairs]
        out[f"{key}cost"] = round(pairs[len(pairs) // 2], 3)
    out["cpu_rtf_without"] = round(base["cpu_rtf"], 2)
    out.pop("dds_rtf_without", None)
    out.update(_floor_figures(floors, runs["without"], base))
    return out


def _floor_figures(floors, singles, base) -> dict:
    """The floor beside single hosting (best of the rounds; the ratio per round, median)."""
    ratios = sorted(s["wall_tick"] / f["wall_tick"] for s, f in zip(singles, floors))
    # CPU time of the process per tick: less sensitive to other work on the machine.
    cpu_ratios = sorted(s["cpu_tick"] / f["cpu_tick"] for s, f in zip(singles, floors))
    return {"floor_rtf": round(max(f["rtf"] for f in floors), 2),
            "floor_ms_per_tick": round(1e3 * min(f["wall_tick"] for f in floors), 3),
            "floor_cpu_rtf": round(max(f["cpu_rtf"] for f in floors), 2),
            "single_rtf": round(base["rtf"], 2),
            "single_ms_per_tick": round(1e3 * base["wall_tick"], 3),
            "single_over_floor": round(ratios[len(ratios) // 2], 2),
            "single_over_floor_pairs": [round(r, 2) for r in ratios],
            "single_over_floor_cpu": round(cpu_ratios[len(cpu_ratios) // 2], 2),
            "floor_same_trajectory": {f["sha"] for f in floors} == {s["sha"] for s in singles}}


# Issue 15, item 5: real-time factor of a 120 s top-strategy foraging trial on 2 cores.
HOSTING_TARGETS = {"per-node": 10.0, "per-layer": 15.0}


def _sig(x: float, digits: int = 4) -> float:
    """``x`` rounded to ``digits`` significant digits."""
    return float(f"{x:.{digits}g}")


def run_hosting(hosting: str, duration: float = 120.0, repeats: int = 3, seed: int = 1) -> dict:
    """A multi-process hosting beside single hosting: ``repeats`` rounds of one trial in each,
    seconds apart (this machine's speed drifts between minutes). ``rtf_*``: simulated s /
    wall s of the trial, its start (every node's ack) included, best of the rounds;
    ``ms_per_tick_*``: steady-state wall time per tick (after the first ticks), best;
    ``single_over``: each round's single-hosting RTF / the hosting's, median.
    ``cpu_ms_per_tick_*``: steady-state CPU time per tick of every process of the trial
    (this one and the schema processes), best; ``rtf_cpu_bound_*``: the real-time factor
    no scheduling could exceed with that much CPU per tick on this machine's cores
    (tick period / (CPU per tick / cores)): the hosting's CPU cost per tick, not its
    waiting, is what a target above that bound would have to cut.
    ``dds_deliveries_per_tick_*``: the messages and service calls the schema processes took
    from DDS per tick (their counts, ``schema_nodes.host.write_counts``; one ``/clock`` per
    process and tick included; the simulator's own not: a lower bound), fewest of the rounds;
    ``ring_cpu_us_per_delivery``: what one DDS delivery costs round a ring of as many
    processes (``schema_nodes.dds_bench``, the cheapest of its rounds, measured after the
    trials); ``ring_cpu_ms_per_tick_*``: what that many deliveries cost per tick at the
    ring's rate, beside ``cpu_ms_per_tick_*`` (a model, not a bound: a process that takes
    several messages per wake-up pays less per message than the ring's one at a time)."""
    from . import runconfig
    cfg = runconfig.load("foraging")
    _trial(cfg, 3.0, seed, None)                          # warm-up: imports, caches
    rounds = [(_trial(cfg, duration, seed, None), _trial(cfg, duration, seed, None, hosting=hosting))
              for _ in range(repeats)]
    ratios = sorted(single["rtf"] / multi["rtf"] for single, multi in rounds)
    key = hosting.replace("-", "_")
    best = max(multi["rtf"] for _, multi in rounds)
    cpu_tick = min(multi["tree_cpu_tick"] for _, multi in rounds)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    period = cfg["robot"]["tick_period"]
    deliveries = min(m["dds_heard"] / m["ticks"] + m["clock_subscriptions"] for _, m in rounds)
    processes = 1 + max(m["processes"] for _, m in rounds)              # and this one
    from schema_nodes import dds_bench
    ring = dds_bench.cheapest(processes, repeats=min(repeats, 2))
    return {"hosting": hosting, "duration": duration, "repeats": repeats,
            "loadavg": [round(x, 2) for x in os.getloadavg()],
            # four significant digits: a loaded machine's 0.2x keeps the ratio's precision
            "rtf_single": _sig(max(single["rtf"] for single, _ in rounds)),
            f"rtf_{key}": _sig(best),
            f"rtf_{key}_rounds": [_sig(multi["rtf"]) for _, multi in rounds],
            "ms_per_tick_single": round(1e3 * min(single["wall_tick"] for single, _ in rounds), 3),
            f"ms_per_tick_{key}": round(1e3 * min(multi["wall_tick"] for _, multi in rounds), 3),
            "single_over": round(ratios[len(ratios) // 2], 2),
            "cpu_ms_per_tick_single": round(1e3 * min(single["tree_cpu_tick"] for single, _ in rounds), 3),
            f"cpu_ms_per_tick_{key}": round(1e3 * cpu_tick, 3),
            "cores": cores,
            f"rtf_cpu_bound_{key}": _sig(period / (cpu_tick / cores)),
            f"dds_processes_{key}": processes,
            f"dds_deliveries_per_tick_{key}": round(deliveries, 1),
            "ring_cpu_us_per_delivery": ring["cpu_us_per_delivery"],
            f"ring_cpu_ms_per_tick_{key}": round(deliveries * 1e-3 * ring["cpu_us_per_delivery"], 3),
            # the same trajectory in every hosting, and no last-resort timeout changed one
            "same_trajectory": len({r["sha"] for pair in rounds for r in pair}) == 1,
            "degraded": any(r["degraded"] for pair in rounds for r in pair),
            "target_rtf": HOSTING_TARGETS[hosting], "target_met": best >= HOSTING_TARGETS[hosting]}
