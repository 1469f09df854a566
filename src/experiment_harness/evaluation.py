"""The comparative experiments: every strategy of a tree over seeded trials, in parallel jobs.

The parent splits the trials of each strategy over `jobs` worker processes, each on a
ROS domain of its own. A worker keeps one session (simulator + controller nodes) per
strategy and runs its trials through the simulator's reset, streaming one JSON line per
trial. The parent collects the lines, then writes the statistics and the figures.

    python -m experiment_harness.evaluation worker --tree foraging --strategy S --seeds 0,2,4 ...
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import selectors
import signal
import subprocess
import sys
import threading
import time

from . import outputs, runconfig
from strategy_trees import viability
from strategy_trees.registry import load_tree

# scipy.stats (strategy_trees.viability imports it at its first test) and the figures
# (matplotlib) are the parent's, at the end of a run: imported where used, not here. A
# worker process (``python -m experiment_harness.evaluation worker``) never needs them, and
# they cost it about 1.8 s of CPU at start-up; the parent starts its workers without them
# and loads them while the workers run (preload_outputs).


def preload_outputs() -> threading.Thread:
    """Import the statistics and figure modules in a background thread (the parent does so
    once its workers run, so that writing the outputs does not wait for the imports)."""
    def load():
        import scipy.stats  # noqa: F401
        from . import figures  # noqa: F401

    thread = threading.Thread(target=load, name="preload-outputs", daemon=True)
    thread.start()
    return thread

POSE_EVERY = 4  # keep every 4th tick of the pose trace for the path figures


def thin_poses(poses, every: int = POSE_EVERY) -> list:
    """Every ``every``-th pose of each robot, in order (``poses``: (t, robot, x, y, yaw) per
    tick and live robot, the robots alternating: thinning the list as a whole would keep
    one robot of two)."""
    count: dict = {}
    out = []
    for pose in poses:
        k = count.get(pose[1], 0)
        count[pose[1]] = k + 1
        if k % every == 0:
            out.append(pose)
    return out


def metric_of(tree: str, summary: dict) -> float:
    """The trial's value of the tree's metric."""
    return float(summary[load_tree(tree).metric_field])


def feeding_times(summary: dict) -> list[float]:
    """A foraging trial's feeding times [s] (its single robot's)."""
    [robot] = summary["robots"].values()
    return robot["feeding_times"]


# --------------------------------------------------------------------------- worker


def worker(argv=None) -> int:
    """Run the given trials of one or more strategies and print one JSON line per trial."""
    parser = argparse.ArgumentParser(prog="experiment_harness.evaluation worker")
    parser.add_argument("--tree", required=True)
    parser.add_argument("--strategy", action="append", default=[], help="with --seeds: these seeds for each")
    parser.add_argument("--seeds", default="", help="comma-separated")
    parser.add_argument("--run", action="append", default=[], metavar="STRATEGY:SEEDS",
                        help="a strategy and its own comma-separated seeds (repeatable)")
    parser.add_argument("--duration", type=float, required=True)
    parser.add_argument("--world")
    parser.add_argument("--params", help="the tree's parameter file replacing the tree's parameter file (tune.py)")
    parser.add_argument("--hosting", default="single")
    parser.add_argument("--fault", action="append", default=[], help="fault spec (experiment_harness.faults)")
    args = parser.parse_args(argv)
    from . import faults as fault_mod
    from .session import Session

    # During a trial SIGTERM only sets the flag run_trial polls (raised there it would come
    # out of a node's callback, which rclpy logs as FATAL); elsewhere it interrupts.
    stop = {"now": False, "in_trial": False}

    def on_signal(signum, frame):
        stop["now"] = True
        if not stop["in_trial"]:
            raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_signal)
    cfg = runconfig.load(args.tree, world_file=args.world, params_file=args.params)
    if args.hosting == "plain":
        return _plain_worker(args, cfg)
    try:
        for strategy, seeds in worker_runs(args):
            session = Session(args.tree, strategy, cfg, hosting=args.hosting, rate="max",
                              duration=args.duration, seed=seeds[0], record_poses=True,
                              faults=fault_mod.parse_all(args.fault))
            try:
                for i, seed in enumerate(seeds):
                    if i > 0:
                        session.reset(seed)
                    stop["in_trial"] = True
                    summary = session.run_trial(stop_when=lambda: stop["now"])
                    stop["in_trial"] = False
                    if stop["now"]:
                        raise KeyboardInterrupt     # the unfinished trial is not reported
                    poses = thin_poses(session.poses)
                    line = {"strategy": strategy, "seed": seed, "summary": summary, "poses": poses}
                    print(json.dumps(line), flush=True)
            finally:
                session.close()
    except KeyboardInterrupt:
        return 130
    return 0


def _plain_worker(args, cfg) -> int:
    """The worker's trials in the plain loop (experiment_harness.floor.PlainTrial): no ROS,
    the trajectories single hosting gives (test/test_evaluation.py), one fresh world per trial."""
    from .floor import PlainTrial
    try:
        for strategy, seeds in worker_runs(args):
            for seed in seeds:
                trial = PlainTrial(args.tree, strategy, cfg, duration=args.duration, seed=seed, record_poses=True)
                trial.run()
                poses = thin_poses(trial.poses)
                print(json.dumps({"strategy": strategy, "seed": seed, "summary": trial.summary(), "poses": poses}),
                      flush=True)
    except KeyboardInterrupt:
        return 130
    return 0


def parse_seeds(text: str) -> list[int]:
    return [int(s) for s in text.split(",") if s != ""]


def worker_runs(args) -> list[tuple[str, list[int]]]:
    """(strategy, seeds) pairs of a worker: --strategy with --seeds, then every --run."""
    runs = [(s, parse_seeds(args.seeds)) for s in args.strategy]
    for item in args.run:
        strategy, _, seeds = item.partition(":")
        runs.append((strategy, parse_seeds(seeds)))
    return [(s, seeds) for s, seeds in runs if seeds]


# --------------------------------------------------------------------------- parent


def plan(strategies, trials: int, seed: int, jobs: int) -> list[list[int]]:
    """Seeds per job: trial i of every strategy uses seed + i; jobs take every jobs-th."""
    seeds = [seed + i for i in range(trials)]
    return [seeds[j::jobs] for j in range(jobs) if seeds[j::jobs]]


def plan_pending(pending: dict, jobs: int) -> list[list[tuple[str, list[int]]]]:
    """(strategy, seeds) runs per job for the trials still to do (strategy -> seeds):
    job j takes every jobs-th pending seed of each strategy; jobs with nothing are left out."""
    out = []
    for j in range(jobs):
        runs = [(s, seeds[j::jobs]) for s, seeds in pending.items() if seeds[j::jobs]]
        if runs:
            out.append(runs)
    return out


def config_identity(tree: str, duration: float, hosting: str, faults, cfg: dict) -> dict:
    """What makes trials of one evaluation comparable: resuming needs all of it equal.
    (The strategies, trial count and first seed may change: trials are keyed by seed.)"""
    files = {role: hashlib.sha256(e["text"].encode()).hexdigest() for role, e in sorted(cfg["files"].items())}
    return {"tree": tree, "duration": float(duration), "hosting": hosting, "faults": list(faults),
            "config_sha256": files}


class TrialLog:
    """trials.jsonl (one trial summary per line) and poses.jsonl (its pose trace) in the
    output directory, appended and flushed as each trial ends: a crash keeps what is done."""

    def __init__(self, out: str):
        self.trials_path = os.path.join(out, "trials.jsonl")
        self.poses_path = os.path.join(out, "poses.jsonl")
        self._handles = None

    def exists(self) -> bool:
        """Whether an earlier run left trials here (an empty log holds none)."""
        return os.path.exists(self.trials_path) and os.path.getsize(self.trials_path) > 0

    def read(self) -> list[dict]:
        """Every complete trial in the log (a torn last line is skipped), with its poses."""
        poses: dict = {}
        for p in _jsonl(self.poses_path):  # the first line of a trial counts, as in trials.jsonl
            poses.setdefault((p["strategy"], p["seed"]), p["poses"])
        records, seen = [], set()
        for r in _jsonl(self.trials_path):
            key = (r["strategy"], r["seed"])
            if key not in seen:
                seen.add(key)
                records.append(dict(r, poses=poses.get(key, [])))
        return records

    def open(self) -> None:
        os.makedirs(os.path.dirname(self.trials_path) or ".", exist_ok=True)
        for path in (self.trials_path, self.poses_path):
            _end_torn_line(path)
        self._handles = (open(self.trials_path, "a"), open(self.poses_path, "a"))

    def append(self, record: dict) -> None:
        if self._handles is None:  # an Evaluation run without prepare()
            self.open()
        trials, poses = self._handles
        poses.write(json.dumps({k: record[k] for k in ("strategy", "seed", "poses")}) + "\n")
        poses.flush()
        trials.write(json.dumps({k: v for k, v in record.items() if k != "poses"}) + "\n")
        trials.flush()  # after the poses: a trial in trials.jsonl has its trace

    def close(self) -> None:
        for handle in self._handles or ():
            handle.close()
        self._handles = None


def _end_torn_line(path: str) -> None:
    """A line a crash cut short ends here, so that the next trial's line stays whole."""
    if not os.path.exists(path) or os.path.getsize(path) == 0:
        return
    with open(path, "rb+") as handle:
        handle.seek(-1, os.SEEK_END)
        if handle.read(1) != b"\n":
            handle.write(b"\n")


def _jsonl(path: str) -> list[dict]:
    if not os.path.exists(path):
        return []
    out = []
    with open(path) as handle:
        for line in handle:
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue  # the line a crash cut short
    return out


class Evaluation:
    """Runs the workers, collects their trial lines and writes the outputs."""

    def __init__(self, tree: str, strategies, trials: int, duration: float, seed: int, jobs: int,
                 world: str | None, out: str, hosting: str = "single", progress=None, faults=(),
                 horizons=(), resume: bool = False, backend=None, params_file=None):
        self.tree, self.strategies, self.trials = tree, list(strategies), trials
        self.horizons = sorted(h for h in horizons if h <= duration)  # foraging: shorter trial lengths
        self.duration, self.seed, self.jobs = duration, seed, jobs
        self.world, self.out, self.hosting = world, out, hosting
        self.progress = progress
        self.faults = [getattr(f, "spec", f) for f in faults]  # spec strings for the workers
        self.resume = resume
        self.lines: list[dict] = []
        self.resumed = 0  # trials taken over from an earlier run's trials.jsonl
        self.procs: list[subprocess.Popen] = []
        self.backend = backend  # None: worker processes here; else where they run (backends.RayBackend)
        self.params_file = params_file  # None: the tree's parameter file
        self.log = TrialLog(out)
        self._preload = None  # the thread importing the output modules (preload_outputs)

    def planned(self) -> dict[str, list[int]]:
        """strategy -> seeds of every trial this evaluation consists of."""
        return {s: [self.seed + i for i in range(self.trials)] for s in self.strategies}

    def prepare(self, cfg: dict) -> None:
        """Before any trial: the output directory takes files, an earlier run's trials are
        resumed (only with resume and the same configuration) or refused, and the log opens.
        Raises outputs.OutputError with one line."""
        outputs.make_dir(self.out, "--out")
        identity = config_identity(self.tree, self.duration, self.hosting, self.faults, cfg)
        run_file = os.path.join(self.out, "run.json")
        if self.log.exists():
            if not self.resume:
                raise outputs.OutputError(f"--out {self.out}: holds the trials of an earlier evaluation "
                                          "(trials.jsonl); add --resume to continue it, or choose another --out")
            check_same_run(run_file, identity, self.out)
            planned = self.planned()
            self.lines = [r for r in self.log.read() if r["seed"] in planned.get(r["strategy"], ())]
            self.resumed = len(self.lines)
        with open(run_file, "w") as handle:
            json.dump(identity, handle, indent=2)
        self.log.open()

    def pending(self) -> dict[str, list[int]]:
        """strategy -> seeds still to run (planned minus those in self.lines)."""
        done = {(r["strategy"], r["seed"]) for r in self.lines}
        return {s: [k for k in seeds if (s, k) not in done] for s, seeds in self.planned().items()}

    def domains(self) -> list[int]:
        base = int(os.environ.get("ROS_DOMAIN_ID", str(1 + os.getpid() % 90)))
        return [1 + (base - 1 + i) % 101 for i in range(self.jobs)]

    def start(self) -> None:
        src = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        for runs, domain in zip(plan_pending(self.pending(), self.jobs), self.domains()):
            env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
            env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
            argv = [sys.executable, "-m", "experiment_harness.evaluation", "worker", "--tree", self.tree,
                    "--duration", str(self.duration), "--hosting", self.hosting]
            for strategy, seeds in runs:
                argv += ["--run", f"{strategy}:{','.join(map(str, seeds))}"]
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
        if self._preload is None:
            self._preload = preload_outputs()   # while the workers run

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
                self.log.append(record)
                if self.progress:
                    self.progress(record)
        failed = 0
        for proc in self.procs:
            if proc.wait() != 0:
                failed += 1
        self.log.close()
        if self._preload is not None:
            self._preload.join()           # no import left running behind the caller's back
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
        """summary.json, table.md (horizons.md) and the figures in `out`; trials.jsonl and
        poses.jsonl were written as the trials came."""
        if self._preload is not None:
            self._preload.join()       # one importer at a time
        tree = load_tree(self.tree)
        by_strategy = group_by_strategy(tree, self.lines)
        summary = self.statistics(tree, by_strategy)
        with open(os.path.join(self.out, "table.md"), "w") as handle:
            handle.write(viability.table_markdown(summary))
        if self.horizons and tree.metric == "feeding_rate":
            times = {s: [feeding_times(r["summary"]) for r in recs] for s, recs in by_strategy.items()}
            summary["horizons"] = viability.horizons(tree, times, self.horizons)
            with open(os.path.join(self.out, "horizons.md"), "w") as handle:
                handle.write(viability.horizons_markdown(tree.name, tree.metric, summary["horizons"]))
        with open(os.path.join(self.out, "summary.json"), "w") as handle:
            json.dump(summary, handle, indent=2)
        self.figures(tree, cfg, summary, by_strategy)
        return summary

    def statistics(self, tree, by_strategy: dict) -> dict:
        """The summary document: per strategy its values, seeds, mean rtf and the tests
        (conflict: censored counts, flags, log-rank and Kaplan-Meier too)."""
        values = {s: [metric_of(self.tree, r["summary"]) for r in recs] for s, recs in by_strategy.items()}
        extra, censored = {}, None
        for s, recs in by_strategy.items():
            rtf = [r["summary"]["rtf"] for r in recs]
            extra[s] = {"seeds": [r["seed"] for r in recs], "rtf_mean": sum(rtf) / len(rtf)}
        if tree.metric == "survival_time":
            censored = {s: [bool(r["summary"]["censored"]) for r in recs] for s, recs in by_strategy.items()}
            for s, flags in censored.items():
                extra[s]["censored"] = sum(flags)
        summary = viability.summarize(tree, values, extra, duration=self.duration, censored=censored)
        summary["duration"] = self.duration
        return summary

    def figures(self, tree, cfg: dict, summary: dict, by_strategy: dict) -> None:
        """Foraging: feeding rates and typical paths; conflict: survival bars, Kaplan-Meier
        curves and the poses of a typical trial of the top strategy."""
        from . import figures
        values = {e["name"]: e["values"] for e in summary["strategies"]}
        typical = {s: typical_trial(recs, values[s], self.tree) for s, recs in by_strategy.items()}
        if tree.metric == "feeding_rate":
            figures.performance_bars(summary, os.path.join(self.out, "feeding_rates.png"), summary["unit"])
            tracks = {s: [(p[2], p[3]) for p in rec["poses"]] for s, rec in typical.items()}
            figures.paths(cfg["world"], tracks, os.path.join(self.out, "paths.png"),
                          "typical path per strategy (median feeding rate)")
            return
        figures.performance_bars(summary, os.path.join(self.out, "survival_times.png"),
                                 "survival time of the weak robot [s]")
        figures.kaplan_meier(summary, os.path.join(self.out, "kaplan_meier.png"),
                             "time [s] (survival of the weak robot)")
        top = [s for s in tree.names() if s in typical][-1]
        rec = typical[top]
        traces: dict[str, list] = {}
        for t, robot, x, y, yaw in rec["poses"]:
            traces.setdefault(robot, []).append((t, x, y, yaw))
        figures.poses_over_time(traces, os.path.join(self.out, "poses.png"),
                                f"{top}: poses in a typical trial (seed {rec['seed']})")


def group_by_strategy(tree, lines) -> dict[str, list[dict]]:
    """strategy -> its trial records, strategies bottom-up and trials by seed."""
    by_strategy: dict[str, list[dict]] = {}
    for record in sorted(lines, key=lambda r: (tree.names().index(r["strategy"]), r["seed"])):
        by_strategy.setdefault(record["strategy"], []).append(record)
    return by_strategy


def check_same_run(run_file: str, identity: dict, out: str) -> None:
    """Resuming: the earlier run's run.json must have this run's configuration."""
    try:
        with open(run_file) as handle:
            earlier = json.load(handle)
    except (OSError, json.JSONDecodeError):
        raise outputs.OutputError(f"--resume: {out} has trials.jsonl but no readable run.json; "
                                  "cannot tell its configuration") from None
    for key, value in identity.items():
        if earlier.get(key) == value:
            continue
        if key == "config_sha256":
            roles = [r for r in value if (earlier.get(key) or {}).get(r) != value[r]]
            what = f"the contents of {', '.join(roles)} differ"
        else:
            what = f"{key} is {value!r}, was {earlier.get(key)!r}"
        raise outputs.OutputError(f"--resume: {out} holds trials of another configuration: {what}")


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
