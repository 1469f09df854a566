"""evaluate.py across worlds (--worlds DIR), and an evaluation that loses nothing: outputs
checked before the first trial, trials.jsonl written as the trials come, --resume."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest
import yaml

from paper_trees.foraging import TREE
from experiment_harness.runconfig import default_path

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EVALUATE = os.path.join(REPO, "scripts", "evaluate.py")
NAMES = TREE.names()
# summary.json of one world: today's fields, nothing renamed.
SUMMARY_FIELDS = {"tree", "metric", "unit", "strategies", "duration"}
PLAIN = ("--hosting", "plain")
# The tests of one `across` evaluation run on one pytest-xdist worker (--dist loadgroup): the
# module fixture is then made once, not once per worker.
ACROSS = pytest.mark.xdist_group("across_worlds")
ENTRY_FIELDS = {"name", "predecessor", "n", "mean", "std", "values", "vs_predecessor", "paper", "seeds", "rtf_mean"}


def evaluate(*args, timeout=1100):
    return subprocess.run([sys.executable, EVALUATE, *args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


def world_variants(directory):
    """Two valid variants of config/world.yaml: obstacles moved; the feeder in the
    south-east corner (near both walls), obstacles elsewhere. Landmarks stay in the corners."""
    with open(default_path("world.yaml")) as handle:
        base = yaml.safe_load(handle)
    half = base["arena"]["size"] / 2
    moved = json.loads(json.dumps(base))
    moved["obstacles"][0]["centre"] = [-0.25, 0.2]
    moved["obstacles"][1]["centre"] = [0.2, -0.1]
    corner = json.loads(json.dumps(base))
    inset = half - base["feeder"]["position"][1]        # the default's distance from the walls
    corner["feeder"]["position"] = [half - inset, -(half - inset)]
    corner["obstacles"][0]["centre"] = [-0.3, 0.3]
    corner["obstacles"][1]["yaw"] = -0.4
    for world in (moved, corner):  # the second robot's default start box would touch obstacle 0
        world["robots"][1]["pose"] = [0.45, -0.1, world["robots"][1]["pose"][2]]
    os.makedirs(directory, exist_ok=True)
    for name, world in (("b_feeder_south_east", corner), ("a_obstacles_moved", moved)):
        with open(os.path.join(directory, f"{name}.yaml"), "w") as handle:
            yaml.safe_dump(world, handle)
    with open(os.path.join(directory, "notes.txt"), "w") as handle:
        handle.write("not a world: only *.yaml files are\n")
    return ["a_obstacles_moved", "b_feeder_south_east"]


@pytest.fixture(scope="module")
def across(tmp_path_factory):
    """2 worlds x 4 strategies x 2 trials x 10 s, 2 jobs, in the plain loop: what is tested here
    is the harness across worlds; the same trials in ROS hosting are test_evaluation.py's."""
    root = tmp_path_factory.mktemp("worlds")
    worlds = world_variants(root / "worlds")
    out = root / "out"
    proc = evaluate("foraging", "--worlds", str(root / "worlds"), "--trials", "2", "--duration", "10",
                    "--seed", "3", "--jobs", "2", "--out", str(out), *PLAIN)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, worlds, root / "worlds", proc


@ACROSS
@pytest.mark.timeout(1200)  # minutes of trials on a busy 2-core machine
def test_each_world_has_its_own_outputs_with_todays_fields(across):
    out, worlds, _, _ = across
    for name in worlds:
        sub = out / name
        summary = json.loads((sub / "summary.json").read_text())
        assert set(summary) == SUMMARY_FIELDS
        assert (summary["tree"], summary["unit"], summary["duration"]) == ("foraging", "feedings per 10 s", 10.0)
        assert [e["name"] for e in summary["strategies"]] == NAMES
        for e in summary["strategies"]:
            assert set(e) == ENTRY_FIELDS and e["seeds"] == [3, 4] and e["n"] == 2
        trials = [json.loads(line) for line in (sub / "trials.jsonl").read_text().splitlines()]
        assert sorted((t["strategy"], t["seed"]) for t in trials) == sorted((n, k) for n in NAMES for k in (3, 4))
        assert all(t["summary"]["seed"] == t["seed"] for t in trials)
        poses = [json.loads(line) for line in (sub / "poses.jsonl").read_text().splitlines()]
        assert {(p["strategy"], p["seed"]) for p in poses} == {(t["strategy"], t["seed"]) for t in trials}
        assert all(len(p["poses"]) > 10 for p in poses)
        run = json.loads((sub / "run.json").read_text())
        assert run["tree"] == "foraging" and run["duration"] == 10.0 and set(run["config_sha256"]) >= {"world"}
        for name_ in ("table.md", "feeding_rates.png", "paths.png"):
            assert (sub / name_).stat().st_size > 0
    # the worlds differ, so do their configurations
    runs = [json.loads((out / n / "run.json").read_text())["config_sha256"]["world"] for n in worlds]
    assert runs[0] != runs[1]


@ACROSS
@pytest.mark.timeout(1200)  # minutes of trials on a busy 2-core machine
def test_worlds_json_counts_the_worlds_where_each_step_holds(across):
    out, worlds, directory, _ = across
    doc = json.loads((out / "worlds.json").read_text())
    assert set(doc) == {"tree", "metric", "unit", "levels", "worlds", "steps", "pooled"}
    assert (doc["tree"], doc["metric"], doc["unit"], doc["levels"]) == ("foraging", "feeding_rate",
                                                                        "feedings per 10 s", [0.95, 0.99])
    assert [w["name"] for w in doc["worlds"]] == worlds                      # sorted by file name
    assert [w["file"] for w in doc["worlds"]] == [str(directory / f"{n}.yaml") for n in worlds]
    summaries = {n: json.loads((out / n / "summary.json").read_text()) for n in worlds}
    for w in doc["worlds"]:
        own = {e["name"]: e for e in summaries[w["name"]]["strategies"]}
        for e in w["strategies"]:
            assert set(e) == {"name", "n", "mean", "std", "vs_predecessor"}
            assert (e["mean"], e["vs_predecessor"]) == (own[e["name"]]["mean"], own[e["name"]]["vs_predecessor"])
    assert [(s["strategy"], s["predecessor"]) for s in doc["steps"]] == list(zip(NAMES[1:], NAMES[:-1]))
    for step in doc["steps"]:
        assert set(step) == {"strategy", "predecessor", "worlds", "confidence", "undefined",
                             "holds_95", "holds_99", "pooled_mean", "pooled_predecessor_mean"}
        tests = [summaries[n]["strategies"][NAMES.index(step["strategy"])]["vs_predecessor"] for n in worlds]
        confidences = [t["confidence"] for t in tests]
        assert step["worlds"] == 2 and step["confidence"] == confidences
        assert step["undefined"] == sum(c is None for c in confidences)
        assert step["holds_95"] == sum(c is not None and c >= 0.95 for c in confidences)
        assert step["holds_99"] == sum(c is not None and c >= 0.99 for c in confidences)
        assert step["holds_99"] <= step["holds_95"] <= step["worlds"] - step["undefined"]
    pooled = {p["name"]: p for p in doc["pooled"]}
    for name in NAMES:
        values = [v for n in worlds for e in summaries[n]["strategies"] if e["name"] == name for v in e["values"]]
        assert pooled[name]["n"] == 4 and pooled[name]["mean"] == pytest.approx(sum(values) / 4)
    for step in doc["steps"]:
        assert step["pooled_mean"] == pooled[step["strategy"]]["mean"]
        assert step["pooled_predecessor_mean"] == pooled[step["predecessor"]]["mean"]
    text = (out / "worlds.md").read_text()
    assert "across 2 worlds" in text and "holds at 95.0%" in text and "holds at 99.0%" in text
    for step in doc["steps"]:
        assert f"| {step['predecessor']} -> {step['strategy']} | {step['holds_95']} / 2 | {step['holds_99']} / 2 |" in text
    assert all(f"| {n} |" in text for n in worlds)
    assert (out / "worlds.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@ACROSS
@pytest.mark.timeout(1200)  # minutes of trials on a busy 2-core machine
def test_rerun_is_refused_without_resume_and_resume_runs_nothing_twice(across):
    out, worlds, directory, _ = across
    again = evaluate("foraging", "--worlds", str(directory), "--trials", "2", "--duration", "10",
                     "--seed", "3", "--out", str(out), *PLAIN)
    assert again.returncode == 2 and "--resume" in again.stderr and "Traceback" not in again.stderr
    before = (out / worlds[0] / "trials.jsonl").read_text()
    other = evaluate("foraging", "--worlds", str(directory), "--trials", "2", "--duration", "11",
                     "--seed", "3", "--out", str(out), "--resume", *PLAIN)
    assert other.returncode == 2 and "duration is 11.0, was 10.0" in other.stderr
    resumed = evaluate("foraging", "--worlds", str(directory), "--trials", "2", "--duration", "10",
                       "--seed", "3", "--out", str(out), "--resume", *PLAIN)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "0 trials (8 resumed from trials.jsonl)" in resumed.stdout
    assert (out / worlds[0] / "trials.jsonl").read_text() == before


@pytest.mark.parametrize("args, message", [
    (["--world", default_path("world.yaml"), "--worlds", "docs"], "not allowed with argument --world"),
    (["--worlds", "/no/such/dir"], "not a directory"),
    (["--worlds", "docs"], "no world files"),
    (["--worlds", "docs", "--degradation"], "--worlds does not apply to --degradation"),
    (["--seed", "-1"], "expected a seed from 0 to 2^63 - 1"),
    (["--seed", str(2 ** 64)], "expected a seed from 0 to 2^63 - 1"),
    (["--seed", str(2 ** 63 - 2), "--trials", "3"], "passes 2^63 - 1"),
    (["--out", "/proc/forbidden"], "--out /proc/forbidden: cannot create"),
    (["--resume"], "--resume needs the --out"),
])
def test_bad_worlds_seeds_and_outputs_are_refused_before_any_trial(args, message):
    proc = evaluate("foraging", "--trials", "1", "--duration", "1", *args, timeout=120)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert message in proc.stderr and "Traceback" not in proc.stderr
    assert "trial/s" not in proc.stderr                        # no progress bar: nothing ran


def test_an_invalid_world_in_the_directory_stops_before_any_trial(tmp_path):
    world_variants(tmp_path / "w")
    (tmp_path / "w" / "c_broken.yaml").write_text(
        (tmp_path / "w" / "a_obstacles_moved.yaml").read_text().replace("radius: 0.03", "radius: -0.03"))
    proc = evaluate("foraging", "--worlds", str(tmp_path / "w"), "--trials", "1", "--duration", "1",
                    "--out", str(tmp_path / "out"), timeout=120)
    assert proc.returncode == 2 and "c_broken.yaml" in proc.stderr and "feeder.radius" in proc.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.timeout(1200)  # minutes of trials on a busy 2-core machine
def test_an_interrupted_evaluation_keeps_its_trials_and_resume_finishes_it(tmp_path):
    out = tmp_path / "out"
    args = ["foraging", "--strategies", "random_wandering", "--trials", "3", "--duration", "10",
            "--jobs", "1", "--seed", "7", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, EVALUATE, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=REPO, start_new_session=True)
    log = out / "trials.jsonl"
    try:
        deadline = time.monotonic() + 400            # a bound for a hung run, not a speed assertion
        while not (log.exists() and log.read_text().count("\n") >= 1):
            assert proc.poll() is None, proc.communicate()[1][-3000:]
            assert time.monotonic() < deadline
            time.sleep(0.2)
        os.kill(proc.pid, signal.SIGTERM)            # the parent stops its workers
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    kept = [json.loads(line) for line in log.read_text().splitlines()]
    assert proc.returncode == 130 and "kept in" in err and "--resume" in err
    assert 1 <= len(kept) < 3 and not (out / "summary.json").exists()
    done = evaluate(*args, "--resume")
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"{3 - len(kept)} trials ({len(kept)} resumed from trials.jsonl)" in done.stdout
    summary = json.loads((out / "summary.json").read_text())
    [entry] = summary["strategies"]
    assert entry["seeds"] == [7, 8, 9]
    first = {r["seed"]: r["summary"]["feedings"] for r in kept}
    assert all(entry["values"][entry["seeds"].index(s)] == v for s, v in first.items())   # the kept trials count
    assert (out / "paths.png").exists()


def test_survival_steps_across_worlds_count_the_log_rank_test_too():
    """Conflict summaries (no simulation): the t-test and the log-rank test counted apart."""
    from experiment_harness import across_worlds
    from paper_trees.conflict import TREE as CONFLICT
    from strategy_trees import viability

    a, b = CONFLICT.names()[:2]
    worlds = []
    for name, times_b, flags_b in (("w1", [10.0, 10.0], [True, True]), ("w2", [3.0, 5.0], [False, False])):
        summary = viability.summarize(CONFLICT, {a: [2.0, 4.0], b: times_b}, duration=10.0,
                                      censored={a: [False, False], b: flags_b})
        worlds.append((name, f"{name}.yaml", summary))
    doc = across_worlds.document(CONFLICT, worlds)
    [step] = doc["steps"]
    assert (step["strategy"], step["predecessor"], step["worlds"]) == (b, a, 2)
    # w1: log-rank 95.5% (known value, test_evaluation.py), one-sample t of [2, 4] vs 10
    assert step["logrank_holds_95"] == 1 and step["logrank_holds_99"] == 0
    assert step["logrank_confidence"][0] == pytest.approx(0.95522, abs=1e-5)
    assert (step["holds_95"], step["holds_99"]) == (1, 0) and step["confidence"][1] < 0.95     # w2: 4.0 vs 3.0, spread 1.41
    assert step["pooled_mean"] == pytest.approx(7.0) and step["pooled_predecessor_mean"] == pytest.approx(3.0)
    text = across_worlds.markdown(doc)
    assert "log-rank holds at 95.0%" in text and f"| {a} -> {b} | 1 / 2 | 0 / 2 | 0 | 7.00 (3.00) | 1 / 2 | 0 / 2 |" in text
