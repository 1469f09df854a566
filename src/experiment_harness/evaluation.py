"""The comparative experiments: every strategy of a tree over seeded trials, in parallel jobs.

The parent splits the trials of each strategy over `jobs` worker processes, each on a
ROS domain of its own. A worker keeps one session (simulator + controller nodes) per
strategy and runs its trials through the simulator's reset, streaming one JSON line per
trial. The parent collects the lines, then writes the statistics and the figures.

    python -m experiment_harness.evaluation worker --tree foraging --strategy S --seeds 0,2,4 ...
"""
from __future__ import annotations

import argparse
import json
import os
import selectors
import signal
import subprocess
import sys
import time

from . import figures, runconfig
from strategy_trees import viability
from strategy_trees.registry import tree_module

POSE_EVERY = 4  # keep every 4th tick of the pose trace for the path figures


def metric_of(tree: str, summary: dict) -> float:
    """The trial's value of the tree's metric."""
    if tree == "foraging":
        return float(summary["feedings"])
    return float(summary["survival_time"])


def feeding_times(summary: dict) -> list[float]:
    """A foraging trial's feeding times [s] (its single robot's)."""
    [robot] = summary["robots"].values()
    return robot["feeding_times"]


# --------------------------------------------------------------------------- worker


def worker(argv=None) -> int:
    """Run the given trials of one or more strategies and print one JSON line per trial."""
    parser = argparse.ArgumentParser(prog="experiment_harness.evaluation worker")
    parser.add_argument("--tree", required=True)
    parser.add_argument("--strategy", action="append", required=True)
    parser.add_argument("--seeds", required=True, help="comma-separated")
    parser.add_argument("--duration", type=float, required=True)
    parser.add_argument("--world")
    parser.add_argument("--params", help="the tree's parameter file replacing config/<tree>.yaml (tune.py)")
    parser.add_argument("--hosting", default="single")
    parser.add_argument("--fault", action="append", default=[], help="fault spec (experiment_harness.faults)")
    args = parser.parse_args(argv)
    from . import faults as fault_mod
    from .session import Session

    stop = {"now": False}

    def on_signal(signum, frame):
        stop["now"] = True
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_signal)
    cfg = runconfig.load(args.tree, world_file=args.world, params_file=args.params)
    seeds = [int(s) for s in args.seeds.split(",") if s != ""]
    try:
        for strategy in args.strategy:
            session = Session(args.tree, strategy, cfg, hosting=args.hosting, rate="max",
                              duration=args.duration, seed=seeds[0], record_poses=True,
                              faults=fault_mod.parse_all(args.fault))
            try:
                for i, seed in enumerate(seeds):
                    if i > 0:
                        session.reset(seed)
                    summary = session.run_trial()
                    poses = [p for k, p in enumerate(session.poses) if k % POSE_EVERY == 0]
                    line = {"strategy": strategy, "seed": seed, "summary": summary, "poses": poses}
                    print(json.dumps(line), flush=True)
            finally:
                session.close()
    except KeyboardInterrupt:
        return 130
    return 0


# --------------------------------------------------------------------------- parent


def plan(strategies, trials: int, seed: int, jobs: int) -> list[list[int]]:
    """Seeds per job: trial i of every strategy uses seed + i; jobs take every jobs-th."""
    seeds = [seed + i for i in range(trials)]
    return [seeds[j::jobs] for j in range(jobs) if seeds[j::jobs]]


class Evaluation:
    """Runs the workers, collects their trial lines and writes the outputs."""

    def __init__(self, tree: str, strategies, trials: int, duration: float, seed: int, jobs: int,
                 world: str | None, out: str, hosting: str = "single", progress=None, faults=(),
                 horizons=(), backend=None, params_file=None):
        self.tree, self.strategies, self.trials = tree, list(strategies), trials
        self.horizons = sorted(h for h in horizons if h <= duration)  # foraging: shorter trial lengths
        self.duration, self.seed, self.jobs = duration, seed, jobs
        self.world, self.out, self.hosting = world, out, hosting
        self.progress = progress
        self.faults = [getattr(f, "spec", f) for f in faults]  # spec strings for the workers
        self.lines: list[dict] = []
        self.procs: list[subprocess.Popen] = []
        self.backend = backend  # None: worker processes here; else where they run (backends.RayBackend)
        self.params_file = params_file  # None: config/<tree>.yaml

    def domains(self) -> list[int]:
        base = int(os.environ.get("ROS_DOMAIN_ID", str(1 + os.getpid() % 90)))
        return [1 + (base - 1 + i) % 101 for i in range(self.jobs)]

    def start(self) -> None:
        src = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        for seeds, domain in zip(plan(self.strategies, self.trials, self.seed, self.jobs), self.domains()):
            env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
            env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
            argv = [sys.executable, "-m", "experiment_harness.evaluation", "worker", "--tree", self.tree,
                    "--seeds", ",".join(map(str, seeds)), "--duration", str(self.duration),
                    "--hosting", self.hosting]
            for s in self.strategies:
                argv += ["--strategy", s]
            if self.world:
                argv += ["--world", self.world]
            if self.params_file:
                argv += ["--params", self.params_file]
            for f in self.faults:
                argv += ["--fault", f]
            if self.backend is not None:  # the same command elsewhere, its lines streamed back
                self.procs.append(self.backend.launch(argv, env))
                continue
            self.procs.append(subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                               text=True, start_new_session=True))

    def collect(self) -> int:
        """Read every worker's lines until all exit; returns the number of failed workers."""
        sel = selectors.DefaultSelector()
        for proc in self.procs:
            sel.register(proc.stdout, selectors.EVENT_READ, ("out", proc))
            sel.register(proc.stderr, selectors.EVENT_READ, ("err", proc))
        open_streams = 2 * len(self.procs)
        self.stderr: dict[int, list[str]] = {p.pid: [] for p in self.procs}
        while open_streams:
            for key, _ in sel.select(timeout=1.0):
                kind, proc = key.data
                line = key.fileobj.readline()
                if not line:
                    sel.unregister(key.fileobj)
                    open_streams -= 1
                    continue
                if kind == "err":
                    self.stderr[proc.pid].append(line)
                    continue
                try:
                    record = json.loads(line)
                except json.JSONDecodeError:
                    continue
                self.lines.append(record)
                if self.progress:
                    self.progress(record)
        failed = 0
        for proc in self.procs:
            if proc.wait() != 0:
                failed += 1
        return failed

    def stop(self) -> None:
        """Stop every worker's process group (Ctrl-C, SIGTERM, failure)."""
        if self.backend is not None:
            return self.backend.stop(self.procs)
        for proc in self.procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 5.0
        for proc in self.procs:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait()

    def write(self, cfg: dict) -> dict:
        """summary.json, table.md, trials.jsonl and the two figures in `out`."""
        module = tree_module(self.tree)
        tree = module.TREE
        os.makedirs(self.out, exist_ok=True)
        by_strategy: dict[str, list[dict]] = {}
        for record in sorted(self.lines, key=lambda r: (tree.names().index(r["strategy"]), r["seed"])):
            by_strategy.setdefault(record["strategy"], []).append(record)
        values = {s: [metric_of(self.tree, r["summary"]) for r in recs] for s, recs in by_strategy.items()}
        extra = {}
        for s, recs in by_strategy.items():
            rtf = [r["summary"]["rtf"] for r in recs]
            extra[s] = {"seeds": [r["seed"] for r in recs], "rtf_mean": sum(rtf) / len(rtf)}
            if self.tree == "conflict":
                extra[s]["censored"] = sum(1 for r in recs if r["summary"]["censored"])
        summary = viability.summarize(tree, values, extra, duration=self.duration)
        summary["duration"] = self.duration
        with open(os.path.join(self.out, "table.md"), "w") as handle:
            handle.write(viability.table_markdown(summary))
        if self.horizons and self.tree == "foraging":
            times = {s: [feeding_times(r["summary"]) for r in recs] for s, recs in by_strategy.items()}
            summary["horizons"] = viability.horizons(tree, times, self.horizons)
            with open(os.path.join(self.out, "horizons.md"), "w") as handle:
                handle.write(viability.horizons_markdown(tree.name, tree.metric, summary["horizons"]))
        with open(os.path.join(self.out, "summary.json"), "w") as handle:
            json.dump(summary, handle, indent=2)
        with open(os.path.join(self.out, "trials.jsonl"), "w") as handle:
            for record in self.lines:
                handle.write(json.dumps({k: v for k, v in record.items() if k != "poses"}) + "\n")
        typical = {s: typical_trial(recs, values[s], self.tree) for s, recs in by_strategy.items()}
        if self.tree == "foraging":
            figures.performance_bars(summary, os.path.join(self.out, "feeding_rates.png"), summary["unit"])
            tracks = {s: [(p[2], p[3]) for p in rec["poses"]] for s, rec in typical.items()}
            figures.paths(cfg["world"], tracks, os.path.join(self.out, "paths.png"),
                          "typical path per strategy (median feeding rate)")
        else:
            figures.performance_bars(summary, os.path.join(self.out, "survival_times.png"),
                                     "survival time of the weak robot [s]")
            top = [s for s in tree.names() if s in typical][-1]
            rec = typical[top]
            traces: dict[str, list] = {}
            for t, robot, x, y, yaw in rec["poses"]:
                traces.setdefault(robot, []).append((t, x, y, yaw))
            figures.poses_over_time(traces, os.path.join(self.out, "poses.png"),
                                    f"{top}: poses in a typical trial (seed {rec['seed']})")
        return summary


def typical_trial(records, values, tree: str) -> dict:
    """The trial whose metric is closest to the strategy's median (first such seed)."""
    ordered = sorted(values)
    median = ordered[len(ordered) // 2]
    return min(zip(records, values), key=lambda rv: (abs(rv[1] - median), rv[0]["seed"]))[0]


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "worker":
        sys.exit(worker(sys.argv[2:]))
    print("usage: python -m experiment_harness.evaluation worker ...; use scripts/evaluate.py", file=sys.stderr)
    sys.exit(2)
