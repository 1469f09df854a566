"""The comparative experiment's outputs: statistics against the predecessor, and what
evaluate.py writes (summary.json, table.md, horizons.md, trials.jsonl, figures)."""
import json
import math
import os
import subprocess
import sys

import pytest
from scipy import stats

from strategy_trees import viability
from paper_trees.foraging import TREE

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NAMES = TREE.names()


def test_the_unit_names_the_trial_length():
    assert TREE.unit_for() == "feedings per 120 s"
    assert TREE.unit_for(96.0) == "feedings per 96 s"
    summary = viability.summarize(TREE, {NAMES[0]: [1, 2], NAMES[1]: [2, 3]}, duration=60.0)
    assert summary["unit"] == "feedings per 60 s"


def test_welch_one_sided_known_values():
    # means 3.5 and 1.5, both sample variances 0.3, n = 6: t = 2 / sqrt(0.1), df = 10
    better = viability.welch_one_sided([3, 3, 4, 4, 3, 4], [1, 2, 1, 2, 2, 1])
    assert better["test"] == "welch" and better["t"] == pytest.approx(2 / math.sqrt(0.1))
    assert better["p_one_sided"] == pytest.approx(stats.t.sf(2 / math.sqrt(0.1), 10))
    assert better["confidence"] > 0.999 and better["reason"] is None
    worse = viability.welch_one_sided([1, 2, 1, 2, 2, 1], [3, 3, 4, 4, 3, 4])
    assert worse["t"] == pytest.approx(-better["t"]) and worse["confidence"] < 0.001


def test_two_constant_samples_are_undefined_never_100_percent():
    same = viability.welch_one_sided([3, 3, 3], [3, 3, 3])
    assert (same["t"], same["p_one_sided"], same["confidence"]) == (None, None, None)
    assert "identical constant samples" in same["reason"]
    apart = viability.welch_one_sided([3.0] * 20, [2.0] * 20)
    assert apart["confidence"] is None and "both samples constant (3.00 vs 2.00)" in apart["reason"]
    assert viability.welch_one_sided([3], [1, 2])["confidence"] is None        # n = 1: no test
    assert viability.confidence_text(apart) == "n/a" and viability.holds(apart, 0.95) is None


def test_a_constant_sample_against_a_varying_one_is_a_one_sample_t_test():
    # [1, 2, 3, 2]: mean 2, s = sqrt(2/3), se = s / 2: t = (3 - 2) / se = 2.449, df 3
    new_constant = viability.welch_one_sided([3, 3, 3], [1, 2, 3, 2])
    assert new_constant["test"] == "one-sample t vs constant 3"
    assert new_constant["t"] == pytest.approx(1 / (math.sqrt(2 / 3) / 2))
    assert new_constant["p_one_sided"] == pytest.approx(stats.t.sf(new_constant["t"], 3))
    assert new_constant["confidence"] == pytest.approx(0.954139, abs=1e-6)
    old_constant = viability.welch_one_sided([1, 2, 3, 2], [3, 3, 3])          # worse than the constant
    assert old_constant["t"] == pytest.approx(-new_constant["t"])
    assert old_constant["confidence"] == pytest.approx(1 - 0.954139, abs=1e-6)


def test_logrank_known_value_with_censored_trials():
    # new: both alive at 10 s (censored); old: deaths at 2 and 4 s. At t = 2: 4 at risk, 2 of
    # them new, 1 death: E = 1/2, V = 1/2 * 3/4 * 2/3; at t = 4: 3 at risk, 2 new: E = 2/3,
    # V = 2/3 * 2/3 * 1/2. No deaths in new: z = -(7/6) / sqrt(1/4 + 2/9).
    r = viability.logrank_one_sided([10, 10], [True, True], [2, 4], [False, False])
    z = -(7 / 6) / math.sqrt(1 / 4 + 2 / 9)
    assert r["test"] == "logrank" and r["z"] == pytest.approx(z)
    assert r["p_one_sided"] == pytest.approx(stats.norm.cdf(z)) and r["confidence"] == pytest.approx(0.95522, abs=1e-5)
    assert viability.logrank_one_sided([5, 5], [True, True], [5, 5], [True, True])["reason"] == "no deaths in either sample"
    tie = viability.logrank_one_sided([5, 5], [False, False], [5, 5], [False, False])
    assert tie["confidence"] is None and "identical" in tie["reason"]


def test_kaplan_meier_steps_and_median():
    km = viability.kaplan_meier([10, 20, 30, 40, 40], [False, False, False, True, True])
    assert km["times"] == [0.0, 10.0, 20.0, 30.0, 40.0]
    assert km["survival"] == pytest.approx([1.0, 0.8, 0.6, 0.4, 0.4]) and km["median"] == 30.0
    # a censored trial leaves the risk set without a step: 2 at risk at 10 s, S = 1/2
    km = viability.kaplan_meier([5, 10, 20], [True, False, False])
    assert km["survival"] == pytest.approx([1.0, 1.0, 0.5, 0.0]) and km["median"] == 10.0
    assert viability.kaplan_meier([50, 60], [True, True])["median"] is None       # never below 1/2


def test_survival_summary_and_table_carry_logrank_beside_t_test():
    from paper_trees.conflict import TREE as CONFLICT
    a, b = CONFLICT.names()[:2]
    summary = viability.summarize(CONFLICT, {a: [2.0, 4.0], b: [10.0, 10.0]},
                                  {a: {"censored": 0}, b: {"censored": 2}}, duration=10.0,
                                  censored={a: [False, False], b: [True, True]})
    first, second = summary["strategies"]
    assert first["logrank_vs_predecessor"] is None and first["censored_trials"] == [False, False]
    assert second["logrank_vs_predecessor"]["z"] == pytest.approx(-(7 / 6) / math.sqrt(1 / 4 + 2 / 9))
    assert second["vs_predecessor"]["test"] == "one-sample t vs constant 10"
    assert second["kaplan_meier"]["median"] is None and first["kaplan_meier"]["median"] == 2.0
    table = viability.table_markdown(summary)
    assert "log-rank z" in table and "| not reached | -1.70 | 0.0448 | 95.5% |" in table


def test_confidence_levels_are_shown_rounded_down():
    assert viability.percent_down(0.98950) == "98.9%"
    assert viability.percent_down(0.99) == "99.0%" and viability.percent_down(1.0) == "100.0%"
    assert viability.percent_down(0.9999999) == "99.9%"


def test_counts_within_a_horizon_cut_the_same_trials_short():
    times = [[16.6, 51.5, 86.4], [32.5, 67.4, 102.3], []]
    assert viability.counts_within(times, 120) == [3, 3, 0]
    assert viability.counts_within(times, 100) == [3, 2, 0]
    assert viability.counts_within(times, 51.5) == [2, 1, 0]      # an event at the end still counts
    rows = viability.horizons(TREE, {NAMES[0]: [[10.0], [50.0]], NAMES[1]: [[10.0, 40.0], [10.0, 90.0]]},
                               [45.0, 100.0])
    assert [r["duration"] for r in rows] == [45.0, 100.0] and rows[0]["unit"] == "feedings per 45 s"
    first, second = rows[0]["strategies"]
    assert (first["name"], first["mean"], second["mean"]) == (NAMES[0], 0.5, 1.5)
    assert second["vs_predecessor"]["confidence"] > 0.5
    text = viability.horizons_markdown("foraging", "feeding_rate", rows)
    assert "| 45 | 0.50 +/- 0.71 | 1.50 +/- 0.71 (" in text and "| 100 | 1.00 +/- 0.00 | 2.00 +/- 0.00 (n/a) |" in text


@pytest.mark.timeout(600)  # 8 trials on a busy 2-core machine
def test_evaluate_writes_the_summary_table_horizons_and_figures(tmp_path):
    """Every foraging strategy for 2 seeded trials of 12 s, on two jobs."""
    out = tmp_path / "eval"
    proc = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "evaluate.py"), "foraging",
                           "--trials", "2", "--duration", "12", "--seed", "5", "--horizons", "6,12",
                           "--out", str(out)], capture_output=True, text=True, timeout=550, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["tree"], summary["metric"], summary["unit"]) == ("foraging", "feeding_rate", "feedings per 12 s")
    assert [s["name"] for s in summary["strategies"]] == NAMES                # bottom-up
    for i, s in enumerate(summary["strategies"]):
        assert s["n"] == 2 and len(s["values"]) == 2 and s["seeds"] == [5, 6]
        assert s["predecessor"] == (NAMES[i - 1] if i else None)
        assert (s["vs_predecessor"] is None) == (i == 0)
        assert (s["paper"]["mean"], s["paper"]["std"]) == TREE.paper[s["name"]]
    trials = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    assert sorted((t["strategy"], t["seed"]) for t in trials) == sorted((n, k) for n in NAMES for k in (5, 6))
    for t in trials:                                 # the feeding times give the count
        robot = t["summary"]["robots"]["khepera1"]
        assert len(robot["feeding_times"]) == robot["feedings"] == t["summary"]["feedings"]
        assert all(0 < x <= 12 for x in robot["feeding_times"])
    assert [row["duration"] for row in summary["horizons"]] == [6.0, 12.0]
    full = {s["name"]: s["mean"] for s in summary["horizons"][1]["strategies"]}
    assert full == {s["name"]: s["mean"] for s in summary["strategies"]}    # cut at the end: the table
    table = (out / "table.md").read_text()
    assert "feedings per 12 s" in table and "1.5 +/- 0.95" in table and "3.6 +/- 0.5" in table
    assert "| 6 |" in (out / "horizons.md").read_text()
    for figure in ("feeding_rates.png", "paths.png"):
        assert (out / figure).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The same evaluation in the plain loop (no ROS): the same trials, values and paths.
    plain = tmp_path / "plain"
    proc = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "evaluate.py"), "foraging", "--hosting", "plain",
                           "--trials", "2", "--duration", "12", "--seed", "5", "--out", str(plain)],
                          capture_output=True, text=True, timeout=550, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ran = {"hosting", "wall_time", "rtf"}

    def results(directory, name):
        return {(t["strategy"], t["seed"]): {k: v for k, v in t.get("summary", t).items() if k not in ran}
                for t in map(json.loads, (directory / name).read_text().splitlines())}
    assert results(plain, "trials.jsonl") == results(out, "trials.jsonl")
    assert results(plain, "poses.jsonl") == results(out, "poses.jsonl")
    assert [s["values"] for s in json.loads((plain / "summary.json").read_text())["strategies"]] == \
        [s["values"] for s in summary["strategies"]]


@pytest.mark.parametrize("args, message", [
    (["conflict", "--horizons", "60"], "applies to trees whose metric is a count per trial"),
    (["foraging", "--duration", "60", "--horizons", "30,90"], "longer than the trials"),
    (["foraging", "--horizons", "ten"], "positive number of seconds"),
    (["foraging", "--hosting", "plain", "--fault", "kill:ir_sensor@1"], "no nodes to fail"),
])
def test_evaluate_refuses_horizons_it_cannot_cut(args, message):
    proc = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "evaluate.py"), *args],
                          capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr


def test_the_trial_log_keeps_whole_lines_after_a_torn_one(tmp_path):
    from experiment_harness.evaluation import TrialLog

    log = TrialLog(str(tmp_path))
    log.append({"strategy": "a", "seed": 1, "summary": {"feedings": 2}, "poses": [[0.0, "k", 0, 0, 0]]})
    log.close()
    with open(log.trials_path, "a") as handle:
        handle.write('{"strategy": "a", "seed": 2, "summ')          # a crash in the middle of a line
    log.open()
    log.append({"strategy": "a", "seed": 3, "summary": {"feedings": 4}, "poses": []})
    log.append({"strategy": "a", "seed": 1, "summary": {"feedings": 9}, "poses": []})   # a duplicate
    log.close()
    records = log.read()
    assert [(r["seed"], r["summary"]["feedings"]) for r in records] == [(1, 2), (3, 4)]
    assert records[0]["poses"] == [[0.0, "k", 0, 0, 0]] and records[1]["poses"] == []


def test_the_pose_trace_is_thinned_per_robot_so_both_robots_of_a_conflict_stay_in_it():
    from experiment_harness.evaluation import thin_poses
    # (t, robot, x, y, yaw) per tick and robot, the two robots alternating as a trial records them
    poses = [(0.064 * k, robot, float(k), 0.0, 0.0) for k in range(10) for robot in ("khepera1", "khepera2")]
    kept = thin_poses(poses, every=4)
    assert [(p[1], p[2]) for p in kept] == [("khepera1", 0.0), ("khepera2", 0.0), ("khepera1", 4.0),
                                            ("khepera2", 4.0), ("khepera1", 8.0), ("khepera2", 8.0)]
    one = [(0.064 * k, "khepera1", float(k), 0.0, 0.0) for k in range(9)]
    assert thin_poses(one, every=4) == [one[0], one[4], one[8]]     # one robot: every 4th tick, as before
