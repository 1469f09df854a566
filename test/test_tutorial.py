"""Every step of docs/tutorial.md, with short trials, so that the tutorial cannot rot.

The tutorial's tree is examples/feeder_keeping.py, built on the foraging tree through the
public API only. Each test runs the tutorial's commands as a user would (scripts, separate
processes) and checks what the tutorial says they show.
"""
import json
import os
import re
import shutil
import signal
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(REPO, "examples", "feeder_keeping.py")
PNG = b"\x89PNG\r\n\x1a\n"
# A hang guard only (wall seconds): a healthy step ends long before, whatever the load.
HANG = 600


def script(name, *args, **kwargs):
    return subprocess.run([sys.executable, os.path.join(REPO, "scripts", name), *args], capture_output=True,
                          text=True, timeout=HANG, cwd=REPO, **kwargs)


def start(argv):
    """A child in its own process group, so that it and its children are stopped together."""
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                            start_new_session=True)


def stop(proc):
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
    return proc.communicate(timeout=HANG)


def test_tree_prints_and_draws_the_tree_and_a_strategys_graph(tmp_path):
    out = script("tree.py", "examples/feeder_keeping.py", "--draw", str(tmp_path / "tree.png"),
                 "--graph", "keep_near_feeder", "--graph-png", str(tmp_path / "graph.png"))
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert text.startswith("feeder_keeping tree - ")
    # Root first, each strategy above those supporting it.
    assert text.index("* anticipate_refill") < text.index("* keep_near_feeder") \
        < text.index("* approach_general_feeder_position")
    assert ("layer keep_near_feeder: drive keep_near_feeder_drive; own schemas feeder_sense; inhibits "
            "approach_visible_feeder_position_drive") in text
    assert "inhibited by touch_full_feeders_drive, approach_full_feeders_drive, avoid_obstacles_drive" in text
    # The composed graph of the new strategy: the foraging layers plus the new one, whose
    # inhibited_by makes obstacle avoidance suppress it.
    assert "graph khepera1:" in text and "layer keep_near_feeder: drive keep_near_feeder_drive" in text
    avoid = next(line for line in text.splitlines() if line.strip().startswith("layer avoid_obstacles:"))
    assert "keep_near_feeder_drive" in avoid
    assert "anticipate_refill" not in text.split("graph khepera1:")[1]   # the layer above is not part of it
    for png in ("tree.png", "graph.png"):
        assert (tmp_path / png).read_bytes()[:8] == PNG


def test_a_misspelt_schema_name_is_reported_at_its_file_and_line(tmp_path):
    """The tutorial's mistake: a typo in the new layer's sources."""
    source = open(EXAMPLE).read()
    typo = ('("position_sense", 0.0), ("feeder_sense", 0.0)]', '("position_sense", 0.0), ("feeder_sens", 0.0)]')
    assert source.count(typo[0]) == 1
    broken = tmp_path / "my_broken_tree.py"
    broken.write_text(source.replace(*typo))
    shutil.copy(os.path.join(REPO, "examples", "feeder_keeping.yaml"), tmp_path)
    line = source[:source.index("KEEP_NEAR_FEEDER = Layer(")].count("\n") + 1
    out = script("tree.py", str(broken))
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip() == (f"error: {broken}:{line}: feeder_keeping tree: layer keep_near_feeder: "
                                  "unknown schema 'feeder_sens' (declare it in the tree's schemas)")
    # The tutorial quotes this message, line number included.
    tutorial = open(os.path.join(REPO, "docs", "tutorial.md")).read()
    assert f"my_tree.py:{line}: feeder_keeping tree: layer keep_near_feeder: unknown schema 'feeder_sens'" in tutorial
    out = script("bringup.py", str(broken), "--rate", "max", "--duration", "5")
    assert out.returncode == 2 and f"{broken}:{line}: " in out.stderr and "Traceback" not in out.stderr


def test_live_run_echo_of_the_new_sense_record_and_analysis(tmp_path):
    """bringup --summary --record, with a default-QoS subscriber in another process hearing
    the new schema's percept (as `ros2 topic echo` would), then analyze.py on the bag."""
    echo = start([sys.executable, os.path.join(REPO, "examples", "echo_percept.py"),
                  "/khepera1/feeder_sense/percept", "--count", "1"])
    try:
        # The run starts once the subscriber exists (a loaded machine may start it slowly;
        # the run at --rate max is over in seconds). EOF instead: it failed, shown below.
        ready = echo.stderr.readline()
        assert ready.startswith("listening on"), ready + echo.communicate(timeout=HANG)[1][-2000:]
        # --rate 5: the run lasts at least 4 s of wall time, so that a subscriber that DDS
        # discovery matches late (the percept topics keep no history, as `ros2 topic echo`
        # expects) still hears one of the later percepts; at --rate max the run can be over
        # before a loaded machine has matched it.
        run = script("bringup.py", "examples/feeder_keeping.py", "--strategy", "keep_near_feeder",
                     "--rate", "5", "--duration", "20", "--quiet",
                     "--summary", str(tmp_path / "run.json"), "--record", str(tmp_path / "bag"))
    finally:
        # It exits by itself once it heard a message (--count 1); else it is stopped here.
        heard, err = stop(echo)
    assert run.returncode == 0, run.stderr[-3000:]
    assert heard, f"the subscriber heard no feeder_sense percept: {err[-2000:]}"
    message = json.loads(heard.splitlines()[0])
    assert message["sender"] == "feeder_sense" and message["fired"] is True
    assert set(message["percept"]) == {"full", "bearing", "distance"}
    summary = json.loads((tmp_path / "run.json").read_text())
    assert summary["strategy"] == "keep_near_feeder" and summary["end"] == "finished"
    robot = summary["robots"]["khepera1"]
    assert robot["feedings"] == len(robot["feeding_times"]) >= 1
    # Seed 0 feeds at 16.6 s; from then on the new layer keeps the robot near the feeder.
    assert summary["drive_ticks"]["khepera1"].get("keep_near_feeder_drive", 0) > 0
    analysis = script("analyze.py", str(tmp_path / "bag"), "--out", str(tmp_path / "analysis"))
    assert analysis.returncode == 0, analysis.stderr[-3000:]
    assert re.search(r"trial \S+ \(seed 0, .*\): feedings in first 120 s", analysis.stdout), analysis.stdout
    (trial,) = json.loads((tmp_path / "analysis" / "metrics.json").read_text())["trials"]
    assert trial["feedings_first_120s"] in (robot["feedings"], {"khepera1": robot["feedings"]})
    for png in ("trajectory.png", "energy.png", "drive_timeline.png", "activation_raster.png"):
        assert (tmp_path / "analysis" / png).read_bytes()[:8] == PNG


def test_evaluate_the_new_strategy_against_its_predecessor(tmp_path):
    out = tmp_path / "eval"
    run = script("evaluate.py", "examples/feeder_keeping.py", "--strategies",
                 "approach_general_feeder_position,keep_near_feeder", "--trials", "2", "--duration", "10",
                 "--out", str(out))
    assert run.returncode == 0, run.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["tree"], summary["metric"], summary["unit"]) == \
        ("feeder_keeping", "feeding_rate", "feedings per 10 s")
    base, new = summary["strategies"]
    assert (base["name"], new["name"]) == ("approach_general_feeder_position", "keep_near_feeder")
    assert new["predecessor"] == "approach_general_feeder_position" and new["seeds"] == [0, 1]
    assert new["vs_predecessor"] is not None and base["vs_predecessor"] is None
    table = (out / "table.md").read_text()
    assert "keep_near_feeder" in table and "feedings per 10 s" in table
    assert len((out / "trials.jsonl").read_text().splitlines()) == 4
    for png in ("feeding_rates.png", "paths.png"):
        assert (out / png).read_bytes()[:8] == PNG


def test_inhibited_by_names_are_checked_at_their_declaration():
    """Layer.inhibited_by (used by the example's layers) refuses a drive no layer has."""
    from paper_trees import foraging
    from strategy_trees import Layer, Strategy, StrategyTree, TreeError
    from strategy_trees.registry import load_tree

    example = load_tree(EXAMPLE)
    keep = example.strategy("keep_near_feeder").layers[0]
    bad = Layer("keep", drive="keep_drive", drive_class=keep.drive_class, sources=keep.sources,
                competences=keep.competences, inhibited_by=("touch_full_feeder_drive",))  # misspelt
    line = bad.origin.rsplit(":", 1)[1]
    tree = StrategyTree(name="t", problem="p", metric="feeding_rate", unit="u", built_on=foraging.TREE,
                        base_strategy="approach_general_feeder_position", schemas=example.schemas,
                        strategies=(Strategy(name="keep", description="d", layers=(bad,)),))
    with pytest.raises(TreeError) as err:
        tree.check()
    assert str(err.value).startswith(f"{__file__}:{line}: t tree: layer keep: inhibited_by names unknown "
                                     "drive 'touch_full_feeder_drive'")
