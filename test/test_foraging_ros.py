"""Foraging strategies running on their own (simulator + every schema a node, one process)."""
import math

import pytest

from rclpy.clock import Clock, ClockType

from experiment_harness import runconfig
from experiment_harness.monitor import ControlMonitor
from experiment_harness.session import Session

CLOCKWISE = ["north_west", "north_east", "south_east", "south_west"]


def run(strategy, duration, seed, robot_overrides=None):
    cfg = runconfig.load("foraging", robot_overrides=robot_overrides)
    box = {}

    def monitor(context):
        box["m"] = ControlMonitor(["khepera1"], context=context)
        return box["m"]

    with Session("foraging", strategy, cfg, duration=duration, seed=seed, record_poses=True,
                 extra_nodes=[monitor]) as session:
        summary = session.run_trial(timeout=300)
        assert session.hear_out(box["m"])
        run.history = list(box["m"].history["khepera1"])
        return summary, list(session.poses), dict(box["m"].ticks["khepera1"]), cfg


def test_random_wanderer_goes_forward_and_turns_away_at_walls():
    summary, poses, drives, cfg = run("random_wandering", 25.0, 2)
    half = cfg["world"]["arena"]["size"] / 2
    assert drives.get("move_drive", 0) > drives.get("avoid_obstacles_drive", 0) > 0
    # It met walls (within 6 cm) and never went through one.
    assert any(max(abs(x), abs(y)) > half - 0.06 for _, _, x, y, _ in poses)
    assert all(max(abs(x), abs(y)) < half for _, _, x, y, _ in poses)
    # Turning away changed its heading by more than 90 degrees at least once.
    yaws = [yaw for *_, yaw in poses]
    turned = max(abs(math.remainder(a - b, 2 * math.pi)) for a in yaws[::10] for b in yaws[::10])
    assert turned > math.pi / 2


def test_structured_explorer_visits_the_corners_clockwise():
    # No energy decay: the explorer must go round even if it misses the feeder.
    summary, poses, drives, cfg = run("structured_exploration", 70.0, 1,
                                      robot_overrides={"energy": {"decay_per_tick": 0.0}})
    corners = {lm["name"]: lm["corner"] for lm in cfg["world"]["landmarks"]}
    visits = []
    for _, _, x, y, _ in poses:
        for name, (cx, cy) in corners.items():
            if math.hypot(x - cx, y - cy) < 0.5 and (not visits or visits[-1] != name):
                visits.append(name)
    assert len(visits) >= 4, visits
    for a, b in zip(visits, visits[1:]):
        assert CLOCKWISE[(CLOCKWISE.index(a) + 1) % 4] == b, visits  # a right turn at every corner
    assert drives["structured_exploration_drive"] > drives.get("move_drive", 0)


def test_a_hungry_robot_with_a_remembered_feeder_turns_toward_it():
    summary, poses, drives, cfg = run("approach_general_feeder_position", 90.0, 5)
    assert summary["feedings"] >= 2
    fx, fy = cfg["world"]["feeder"]["position"]
    pose_at = {round(t / 0.064): (x, y, yaw) for t, _, x, y, yaw in poses}
    general = [k for k, d in run.history if d == "approach_general_feeder_position_drive" and k in pose_at]
    assert len(general) > 10
    # Group the ticks in control into episodes; in each the robot ends up facing the feeder
    # more squarely than it started.
    episodes, current = [], [general[0]]
    for k in general[1:]:
        if k - current[-1] > 3:
            episodes.append(current)
            current = []
        current.append(k)
    episodes.append(current)

    def off(k):
        x, y, yaw = pose_at[k]
        return abs(math.remainder(math.atan2(fy - y, fx - x) - yaw, 2 * math.pi))

    long = [e for e in episodes if len(e) >= 5]
    assert long
    assert sum(off(e[-1]) < off(e[0]) for e in long) > len(long) / 2


def test_a_robot_beside_the_feeder_after_feeding_leaves_its_corner(tmp_path):
    # Start where the exploration reaches the feeder (from the south, heading north): it
    # feeds at once, then the empty feeder is an obstacle ahead and the next corner
    # (north-east) is out of view. Whichever way the avoidance turns it (the IR noise of
    # the seed decides), the search turns on the same way and the robot leaves.
    import yaml
    world = yaml.safe_load(open(runconfig.default_path("world.yaml")))
    world["robots"][0].update(pose=[-0.568, 0.505, 1.745], jitter_xy=0.0, jitter_yaw=0.0)
    path = tmp_path / "world.yaml"
    path.write_text(yaml.safe_dump(world))
    cfg = runconfig.load("foraging", world_file=str(path))
    fx, fy = cfg["world"]["feeder"]["position"]
    with Session("foraging", "structured_exploration", cfg, duration=12.0, seed=0,
                 record_poses=True) as session:
        for seed in range(4):
            if seed:
                session.reset(seed)
            summary = session.run_trial(timeout=300)
            assert summary["feedings"] == 1, seed
            t_end, _, x, y, _ = session.poses[-1]
            assert math.hypot(x - fx, y - fy) > 0.4, (seed, x, y)


def test_random_wanderer_approaches_a_visible_full_feeder_and_feeds_on_contact(tmp_path):
    # Half a metre south-east of the feeder, facing it: the full feeder is in view at once.
    import yaml
    world = yaml.safe_load(open(runconfig.default_path("world.yaml")))
    fx, fy = world["feeder"]["position"]
    x0, y0 = fx + 0.35, fy - 0.35
    world["robots"][0].update(pose=[x0, y0, math.atan2(fy - y0, fx - x0)], jitter_xy=0.0, jitter_yaw=0.0)
    path = tmp_path / "world.yaml"
    path.write_text(yaml.safe_dump(world))
    cfg = runconfig.load("foraging", world_file=str(path))
    box = {}

    def monitor(context):
        box["m"] = ControlMonitor(["khepera1"], context=context)
        return box["m"]

    with Session("foraging", "random_wandering", cfg, duration=8.0, seed=0, record_poses=True,
                 extra_nodes=[monitor]) as session:
        summary = session.run_trial(timeout=300)
        assert session.hear_out(box["m"])
    robot = summary["robots"]["khepera1"]
    assert summary["feedings"] == 1 and robot["feeding_times"][0] < 6.0, robot
    # Energy 2.0 at the feeding, then the decay of the ticks since.
    decay = cfg["robot"]["energy"]["decay_per_tick"]
    ticks_since = round((summary["sim_time"] - robot["feeding_times"][0]) / 0.064)
    assert robot["energy"] == pytest.approx(2.0 - decay * ticks_since, abs=2 * decay)
    drives = box["m"].ticks["khepera1"]
    assert drives.get("approach_full_feeders_drive", 0) > 10 and drives.get("touch_full_feeders_drive", 0) > 0


def test_a_hungry_robot_heads_for_the_remembered_feeder_position_when_it_is_in_view():
    summary, poses, drives, cfg = run("approach_visible_feeder_position", 60.0, 0)
    assert summary["feedings"] >= 2
    fx, fy = cfg["world"]["feeder"]["position"]
    dist = {round(t / 0.064): math.hypot(fx - x, fy - y) for t, _, x, y, _ in poses}
    visible = [k for k, d in run.history if d == "approach_visible_feeder_position_drive" and k in dist]
    assert len(visible) > 30, drives
    # While the drive is in control the robot closes in on the remembered position, from
    # over a metre away, until the full feeder's own approach takes over; a feeding follows.
    assert max(dist[k] for k in visible) > 1.0
    closing = sum(dist[b] < dist[a] for a, b in zip(visible, visible[1:]) if b - a == 1)
    steps = sum(1 for a, b in zip(visible, visible[1:]) if b - a == 1)
    assert closing > 0.8 * steps, (closing, steps)
    start, end = visible[0], max(k for k in visible if k - visible[0] < round(15 / 0.064))
    assert dist[end] < dist[start] - 0.3, (dist[start], dist[end])
    feedings = summary["robots"]["khepera1"]["feeding_times"]
    assert any(0 < t - end * 0.064 < 10.0 for t in feedings), (end * 0.064, feedings)


class SlowMonitor(ControlMonitor):
    """A monitor far behind, as a subscriber on a busy machine can be: it takes in nothing
    until ``released``, then five messages per 50 ms of wall time (a steady-clock timer:
    simulated time stands still once the trial is over)."""

    def __init__(self, robots, context=None):
        super().__init__(robots, context=context)
        self.queue, self.released = [], False
        self.create_timer(0.05, self.take_some, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_control(self, robot, text):
        self.queue.append((robot, text))

    def take_some(self):
        if self.released:
            for robot, text in self.queue[:5]:
                ControlMonitor.on_control(self, robot, text)
            del self.queue[:5]


def test_the_drive_counts_cover_every_tick_of_the_trial_however_late_they_arrive():
    """Session.hear_out: what bringup's summary counts as drive_ticks is the whole trial's,
    not what had arrived when the simulator ended it (a loaded machine left the last 70
    ticks of a 20 s run uncounted)."""
    cfg = runconfig.load("foraging")
    box = {}

    def monitor(context):
        box["m"] = SlowMonitor(["khepera1"], context=context)
        return box["m"]

    with Session("foraging", "random_wandering", cfg, duration=4.0, seed=1, extra_nodes=[monitor]) as session:
        session.run_trial(timeout=300)
        behind = sum(box["m"].ticks["khepera1"].values())
        box["m"].released = True
        ticks = dict(session.sim.command_ticks)
        assert session.hear_out(box["m"])
        heard = [tick for tick, _ in box["m"].history["khepera1"]]
    assert ticks["khepera1"] == heard[-1] and heard == list(range(heard[0], heard[0] + len(heard)))
    assert len(heard) >= round(4.0 / 0.064) and behind == 0      # every tick once, all heard after the end
