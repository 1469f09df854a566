"""tune.py: a layer's parameters searched for viability against its predecessor - clear
refusals of bad input, and end to end with tiny trials: the report files, the parameter file left
alone, and a rerun that resumes the study instead of starting again."""
import json
import os
import subprocess
import sys

import pytest
import yaml

from experiment_harness import runconfig, tuning

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TUNE = os.path.join(REPO, "scripts", "tune.py")
STRATEGY = "approach_general_feeder_position"


def _tune(*args, timeout=900):
    return subprocess.run([sys.executable, TUNE, "foraging", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


def test_parameter_ranges_are_parsed_and_checked():
    # What the schemas get: the file's values and the derived ones (low_energy.threshold).
    from strategy_trees.composition import effective_params
    from strategy_trees.registry import load_tree
    params = effective_params(load_tree("foraging"), runconfig.load("foraging"))
    assert tuning.parse_params("move.speed=0.08:0.16, low_energy.threshold=1.5:1.9", params) == {
        "move.speed": (0.08, 0.16), "low_energy.threshold": (1.5, 1.9)}
    for text, message in [("moove.speed=0:1", "unknown parameter"), ("move.speed=0.2:0.1", "finite low < high"),
                          ("move.speed=0.1:0.1", "finite low < high"), ("move.speed=0.1", "section.key=low:high"),
                          ("move.speed=a:b", "must be numbers"), ("move.speed=0:inf", "finite low < high"),
                          ("structured_exploration.sequence=0:1", "unknown parameter"),
                          ("move.speed=0:1,move.speed=0:2", "given twice"), ("", "at least one")]:
        with pytest.raises(tuning.TuneError, match=message):
            tuning.parse_params(text, params)
    candidate = tuning.candidate_params(params, {"move.speed": 0.1})
    assert candidate["move"]["speed"] == 0.1 and params["move"]["speed"] == 0.12      # the base untouched


@pytest.mark.parametrize("args, message", [
    (["--params", "move.speed=0.1:0.2", "--budget", "0"], "expected at least 1, got 0"),
    (["--params", "moove.speed=0.1:0.2", "--budget", "1"], "unknown parameter"),
    (["--params", "move.speed=0.3:0.2", "--budget", "1"], "finite low < high"),
    (["--params", "move.speed=0.1:0.2", "--budget", "1", "--worlds", "/nonexistent"], "not a directory"),
])
def test_bad_input_is_refused_in_one_line(args, message, tmp_path):
    proc = _tune("--strategy", STRATEGY, "--out", str(tmp_path / "t"), *args, timeout=120)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "t").exists()


def test_the_first_strategy_has_no_predecessor_to_tune_against(tmp_path):
    proc = _tune("--strategy", "random_wandering", "--params", "move.speed=0.1:0.2", "--budget", "1",
                 "--out", str(tmp_path / "t"), timeout=120)
    assert proc.returncode == 2 and "no predecessor" in proc.stderr


@pytest.mark.timeout(1800)  # two searches and their held-back evaluations on a busy 2-core machine
def test_tune_reports_and_resumes(tmp_path):
    out = tmp_path / "tune"
    from strategy_trees.registry import load_tree
    config = load_tree("foraging").params_file
    before = open(config).read()
    common = ["--strategy", STRATEGY, "--params", "low_energy.threshold=1.5:1.9,move.speed=0.08:0.14",
              "--trials", "2", "--holdout", "1", "--duration", "8", "--seed", "4", "--out", str(out)]
    # The search in the plain loop, resumed in single hosting: the same trials either way.
    first = _tune(*common, "--hosting", "plain", "--budget", "1")
    assert first.returncode == 0, first.stderr[-3000:]
    assert "(the predecessor) on the search seeds" in first.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["completed"] == 1 and report["best"]["trial"] == 0
    first_params = report["best"]["params"]
    first_held = report["held_back"]

    again = _tune(*common, "--budget", "2")                       # resumes: one more candidate
    assert again.returncode == 0, again.stderr[-3000:]
    assert "resuming" in again.stderr and "(the predecessor) on the search seeds" not in again.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["completed"] == 2 and report["budget"] == 2
    for fixed in ("approach_visible_feeder_position (predecessor)", f"{STRATEGY} (foraging.yaml)"):
        assert report["held_back"][fixed] == first_held[fixed]     # plain loop and single hosting alike
    assert report["settings"]["strategy"] == STRATEGY and report["settings"]["predecessor"] == \
        "approach_visible_feeder_position"
    assert report["held_back_seeds"] == [6]                         # after the search seeds 4, 5
    assert set(report["held_back"]) == {"approach_visible_feeder_position (predecessor)",
                                        f"{STRATEGY} (foraging.yaml)", f"{STRATEGY} (tuned)"}
    assert all(list(v) == ["default"] and len(v["default"]) == 1 for v in report["held_back"].values())
    import optuna
    study = optuna.load_study(study_name=f"foraging-{STRATEGY}", storage=f"sqlite:///{out / 'study.db'}")
    assert [t.params for t in study.trials if t.number == 0] == [first_params]     # the first run's candidate kept
    for t in study.trials:
        assert 1.5 <= t.params["low_energy.threshold"] <= 1.9 and 0.08 <= t.params["move.speed"] <= 0.14
        assert len(t.user_attrs["values"]["default"]) == 2

    best = yaml.safe_load((out / "best.yaml").read_text())
    assert best == {"low_energy": {"threshold": report["best"]["params"]["low_energy.threshold"]},
                    "move": {"speed": report["best"]["params"]["move.speed"]}}
    text = (out / "report.md").read_text()
    assert "Held-back seeds 6..6" in text and "foraging.yaml is unchanged" in text
    assert (out / "search.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert open(config).read() == before                          # tuned values never written into the parameter file

    other = _tune(*[a if a != "2" else "3" for a in common], "--budget", "2", timeout=120)   # --trials 3
    assert other.returncode == 2 and "other settings (trials)" in other.stderr
