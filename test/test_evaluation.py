"""The comparative experiment's outputs: statistics against the predecessor, and what
evaluate.py writes (summary.json, table.md, horizons.md, trials.jsonl, figures)."""
import json
import os
import subprocess
import sys

import pytest

from strategy_trees import viability
from paper_trees.foraging import TREE

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NAMES = TREE.names()


def test_the_unit_names_the_trial_length():
    assert TREE.unit_for() == "feedings per 120 s"
    assert TREE.unit_for(96.0) == "feedings per 96 s"
    summary = viability.summarize(TREE, {NAMES[0]: [1, 2], NAMES[1]: [2, 3]}, duration=60.0)
    assert summary["unit"] == "feedings per 60 s"


def test_welch_one_sided_confidence_and_the_degenerate_cases():
    better = viability.welch_one_sided([3, 3, 4, 4, 3, 4], [1, 2, 1, 2, 2, 1])
    assert better["t"] > 0 and better["confidence"] > 0.999
    worse = viability.welch_one_sided([1, 2, 1, 2, 2, 1], [3, 3, 4, 4, 3, 4])
    assert worse["confidence"] < 0.001
    # No variance at all: the test is undefined; better by the means or not.
    assert viability.welch_one_sided([3, 3], [2, 2]) == {"t": None, "p_one_sided": 0.0, "confidence": 1.0}
    assert viability.welch_one_sided([2, 2], [2, 2])["confidence"] == 0.0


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
    assert "| 45 | 0.50 +/- 0.71 | 1.50 +/- 0.71 (" in text and "| 100 | 1.00 +/- 0.00 | 2.00 +/- 0.00 (100.0%) |" in text


def test_evaluate_writes_the_summary_table_horizons_and_figures(tmp_path):
    """Every foraging strategy for 2 seeded trials of 12 s, on two jobs."""
    out = tmp_path / "eval"
    proc = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "evaluate.py"), "foraging",
                           "--trials", "2", "--duration", "12", "--seed", "5", "--horizons", "6,12",
                           "--out", str(out)], capture_output=True, text=True, timeout=300, cwd=REPO)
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


@pytest.mark.parametrize("args, message", [
    (["conflict", "--horizons", "60"], "applies to trees whose metric is a count per trial"),
    (["foraging", "--duration", "60", "--horizons", "30,90"], "longer than the trials"),
    (["foraging", "--horizons", "ten"], "positive number of seconds"),
])
def test_evaluate_refuses_horizons_it_cannot_cut(args, message):
    proc = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "evaluate.py"), *args],
                          capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
