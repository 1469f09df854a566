"""Short ROS runs of the conflict tree: both robots in one lockstep world (test/conftest.py
puts this process on a ROS domain of its own, localhost only)."""
import pytest

from experiment_harness import runconfig
from experiment_harness.session import Session

# Two robots' full graphs (some 40 schemas) on a busy 2-core machine: the default 120 s
# was exceeded at load average 50 (no timed assertion: the outcome does not depend on it).
pytestmark = pytest.mark.timeout(600)


def test_a_fight_injures_both_in_proportion_to_the_other_and_the_weak_dies_first():
    # A fiercer injury rate than config/khepera.yaml so that one fight fits a short test
    # (the attacker, slower than a cruising robot, may need a while to make contact).
    cfg = runconfig.load("conflict", robot_overrides={"injury": {"rate": 0.008}})
    duration = 90.0
    with Session("conflict", "uncritical_fighting", cfg, duration=duration, seed=0) as session:
        summary = session.run_trial(timeout=600)
    strong, weak = summary["robots"]["khepera1"], summary["robots"]["khepera2"]
    assert summary["weak_robot"] == "khepera2" and not summary["censored"]
    assert not weak["alive"] and strong["alive"]
    assert weak["injury"] > cfg["robot"]["injury"]["threshold"]
    # The trial ends with the weak robot's death (nothing after it changes the metric).
    assert summary["sim_time"] == pytest.approx(weak["death_time"]) and weak["death_time"] < duration
    # Every contact tick: weak += rate * 1.0, strong += rate * 0.6, until the weak one died.
    assert strong["injury"] == pytest.approx(0.6 * weak["injury"], rel=1e-6)


def test_both_robots_run_in_one_lockstep_world_deterministically_per_seed():
    cfg = runconfig.load("conflict")
    with Session("conflict", "stylized_hierarchy_formation", cfg, duration=12.0, seed=3,
                 record_poses=True) as session:
        first = session.run_trial(timeout=240)
        tracks = {}
        for _, robot, x, y, _ in session.poses:
            tracks.setdefault(robot, []).append((x, y))
        session.reset(3)
        again = session.run_trial(timeout=240)
    assert first["trajectory_sha256"] == again["trajectory_sha256"]
    assert first["command_timeouts"] == 0 == again["command_timeouts"]
    assert set(tracks) == {"khepera1", "khepera2"}
    for robot, track in tracks.items():
        assert len(track) == round(12.0 / 0.064)  # one pose per tick: both in lockstep
        (x0, y0), (x1, y1) = track[0], track[-1]
        assert abs(x1 - x0) + abs(y1 - y0) > 0.05, f"{robot} did not move"
