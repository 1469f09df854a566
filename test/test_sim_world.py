"""Simulator physics, sensors and metabolism, without ROS (khepera_sim.World)."""
import math

import numpy as np
import pytest

from khepera_sim.config import load_config
from khepera_sim.world import World

CFG = load_config()
R = CFG.robot["body"]["diameter"] / 2
HALF = CFG.world["arena"]["size"] / 2


def make(robots=1, seed=0, **overrides):
    return World(load_config(robot_overrides=overrides or None), robots=robots, seed=seed)


def run(world, ticks, cmd=(0.0, 0.0)):
    events = []
    for _ in range(ticks):
        world.sense()
        events += world.step({n: cmd for n in world.names})
    return events


# ------------------------------------------------------------------ walls and IR

def test_robot_stops_at_wall_and_front_ir_follows_the_curve():
    world = make(wheels={"noise_sd": 0.0})
    name = world.names[0]
    world.set_pose(name, 0.45, 0.0, 0.0)  # facing the east wall (x = +HALF)
    ir = world.ir
    front = [2, 3]  # +10 and -10 degrees
    values, xs = [], []
    for _ in range(80):  # 0.1 m/s for 5.1 s: far more than the 0.27 m to the wall
        r = world.sense()[name]
        x = r.pose[0]
        # True distance along the +/-10 deg rays from the rim to the wall, from geometry.
        for i in front:
            a = ir.angles[i]
            expected_d = (HALF - x - R * math.cos(a)) / math.cos(a)
            assert r.ir_distance[i] == pytest.approx(expected_d, abs=1e-6)
            v = ir.value(expected_d)
            # Within 5 sigma of the proportional noise around the documented curve.
            assert abs(r.ir_value[i] - v) <= 5 * ir.noise_sd * v + 1e-9
            # The published range is the curve inverted at the noisy value.
            if v > 0:
                lo, hi = ir.distance(v * (1 + 5 * ir.noise_sd)), ir.distance(v * (1 - 5 * ir.noise_sd))
                assert lo - 1e-12 <= r.ir_range[i] <= hi + 1e-12
                assert expected_d <= ir.min_range or lo <= expected_d <= hi
            else:
                assert math.isinf(r.ir_range[i]) and expected_d > ir.max_range
        values.append(r.ir_value[front].mean())
        xs.append(x)
        world.step({name: (0.1, 0.0)})
    xs = np.array(xs)
    # Stopped by the wall: resting within the collision slop, never deeper than one
    # physics substep of travel (contacts are found after positions are integrated).
    substep_travel = 0.1 * CFG.robot["tick_period"] / CFG.robot["physics_substeps"]
    assert xs[-1] == pytest.approx(HALF - R, abs=1e-3)
    assert xs.max() <= HALF - R + substep_travel
    assert abs(xs[-1] - xs[-10]) < 1e-4
    # Far away: nothing in range (0, +inf); at the wall: saturated reading, minimum range.
    first = world.ir
    assert values[0] == 0.0
    assert values[-1] == pytest.approx(first.max_value, rel=0.05)
    r = world.sense()[name]
    assert np.all(np.isfinite(r.ir_range[front]))
    assert np.all(r.ir_range[front] <= first.min_range + 0.003)
    # The reading rises as the robot approaches (smoothed over noise).
    approach = np.array(values[: int(np.argmax(xs >= HALF - R - 1e-3))])
    rising = approach[approach > 0]
    assert len(rising) >= 3 and np.all(np.diff(rising) > -5 * first.noise_sd * rising[1:])


def test_ir_range_inverts_the_curve_and_is_inf_out_of_range():
    ir = make().ir
    d = np.array([0.0, 0.005, 0.02, 0.035, 0.049, 0.051, np.inf])
    v = ir.value(d)
    assert v[0] == v[1] == ir.max_value
    assert v[2] == pytest.approx(1100 * math.exp(-(0.02 - 0.01) / 0.025))
    assert v[-2] == 0.0 and v[-1] == 0.0
    back = ir.distance(v)
    assert back[2:5] == pytest.approx(d[2:5])
    assert back[0] == pytest.approx(ir.min_range)
    assert np.isinf(back[-1]) and np.isinf(back[-2])


def _near_wall_trace(seed, ticks=40):
    world = make(seed=seed)
    name = world.names[0]
    world.set_pose(name, HALF - R - 0.02, 0.0, 0.0)  # 2 cm from the wall: IR in range
    ir_values, poses = [], []
    for _ in range(ticks):
        ir_values.append(world.sense()[name].ir_value.copy())
        world.step({name: (0.05, 0.4)})
        poses.append(world.robot(name).pose)
    return np.array(ir_values), np.array(poses)


def test_ir_and_wheel_noise_reproducible_per_seed_and_different_across_seeds():
    ir_a, pose_a = _near_wall_trace(3)
    ir_b, pose_b = _near_wall_trace(3)
    ir_c, pose_c = _near_wall_trace(4)
    assert np.array_equal(ir_a, ir_b) and np.array_equal(pose_a, pose_b)
    assert not np.array_equal(ir_a[0], ir_c[0])      # same pose, different IR noise
    assert not np.array_equal(pose_a[0], pose_c[0])  # same start and command, different wheel noise
    # Wheel noise is proportional and small: one tick of 0.05 m/s moves ~3.2 mm.
    assert np.linalg.norm(pose_a[0, :2] - pose_c[0, :2]) < 1e-3


# ------------------------------------------------------------------ metabolism

def test_feeder_contact_feeds_to_max_empties_and_refills():
    world = make()
    name = world.names[0]
    fx, fy = CFG.world["feeder"]["position"]
    rf = CFG.world["feeder"]["radius"]
    start = (fx + 0.1, fy - 0.1)
    world.set_pose(name, *start, 0.0)
    run(world, 5)
    assert world.robot(name).energy < 1.0 and world.feeder.full
    world.set_pose(name, fx + R + rf + 0.005, fy, 0.0)  # 5 mm gap < contact_distance
    events = run(world, 1)
    assert [e["type"] for e in events] == ["feeding"]
    robot = world.robot(name)
    assert robot.energy == CFG.robot["energy"]["max"] and robot.feedings == 1
    assert not world.feeder.full
    assert world.sense()[name].charging
    # Still touching an empty feeder: no feeding, energy decays.
    refill = math.ceil(CFG.world["feeder"]["refill_time"] / CFG.robot["tick_period"] - 1e-9)
    world.set_pose(name, *start, 0.0)
    assert run(world, refill - 2) == [] and not world.feeder.full
    world.set_pose(name, fx + R + rf + 0.005, fy, 0.0)
    assert run(world, 1) == [] and not world.feeder.full
    assert world.robot(name).energy < CFG.robot["energy"]["max"]
    events = run(world, 1)  # refill_ticks after the feeding: full again, and fed at once
    assert [e["type"] for e in events] == ["feeding"]
    assert world.robot(name).feedings == 2


def test_energy_decay_kills_never_feeding_robot_at_configured_time_and_removes_it():
    e = CFG.robot["energy"]
    world = make()
    name = world.names[0]
    world.set_pose(name, 0.4, -0.5, 0.0)
    death_tick = round(e["initial"] / e["decay_per_tick"])
    assert run(world, death_tick - 1) == []
    robot = world.robot(name)
    assert robot.alive and robot.energy == pytest.approx(e["decay_per_tick"])
    events = run(world, 1)
    assert [(ev["type"], ev["robot"], ev["cause"]) for ev in events] == [("death", name, "energy")]
    assert events[0]["time"] == pytest.approx(death_tick * CFG.robot["tick_period"])
    assert not robot.alive and robot.body not in world.space.bodies
    assert world.sense() == {}
    assert world.stats()["death_time"][name] == pytest.approx(40.0)


def test_injury_only_in_proximity_and_proportional_to_others_strength():
    world = make(robots=2, energy={"decay_per_tick": 0.0})
    a, b = world.names
    inj = CFG.robot["injury"]
    strength = {s["name"]: s["strength"] for s in CFG.world["robots"]}
    world.set_pose(a, 0.3, -0.4, 0.0)
    world.set_pose(b, -0.3, 0.4, 0.0)
    run(world, 10)
    assert world.robot(a).injury == 0.0 and world.robot(b).injury == 0.0
    gap = inj["proximity"] - 0.01
    world.set_pose(a, 0.3, -0.4, 0.0)
    world.set_pose(b, 0.3 - gap, -0.4, 0.0)
    run(world, 10)
    assert world.robot(a).injury == pytest.approx(10 * inj["rate"] * strength[b])
    assert world.robot(b).injury == pytest.approx(10 * inj["rate"] * strength[a])
    # What a robot can feel directly: the injury of the last tick, the other's strength times the rate.
    assert world.sense()[a].injury_received == pytest.approx(inj["rate"] * strength[b])
    assert strength[a] != strength[b]
    world.set_pose(b, -0.3, 0.4, 0.0)
    run(world, 10)
    assert world.robot(a).injury == pytest.approx(10 * inj["rate"] * strength[b])
    assert world.sense()[a].injury_received == 0.0


def test_injury_over_threshold_kills_the_weaker_first():
    world = make(robots=2, energy={"decay_per_tick": 0.0}, injury={"rate": 0.1})
    a, b = world.names  # khepera1 strength 1.0, khepera2 0.6
    world.set_pose(a, 0.3, -0.4, 0.0)
    world.set_pose(b, 0.3 - 0.06, -0.4, 0.0)
    events = run(world, 11)  # b: 11 * 0.1 * 1.0 = 1.1 > 1.0; a: 11 * 0.1 * 0.6 = 0.66
    deaths = [(e["robot"], e["cause"]) for e in events if e["type"] == "death"]
    assert deaths == [(b, "injury")]
    assert world.robot(a).alive and not world.robot(b).alive


# ------------------------------------------------------------------ camera

def test_camera_sees_landmark_colour_in_the_columns_geometry_predicts():
    world = make(camera={"noise_sd": 0.0})
    name = world.names[0]
    yaw = -math.pi / 4
    world.set_pose(name, 0.0, 0.0, yaw)  # centre of the arena, looking at the south-east corner
    lm = next(l for l in CFG.world["landmarks"] if l["name"] == "south_east")
    cx, cy = lm["corner"]
    ext = lm["extent"]
    # Panel ends on the east wall (cx, cy + ext) and the south wall (cx - ext, cy).
    b_east = math.atan2(cy + ext, cx) - yaw    # > 0: left of the heading
    b_south = math.atan2(cy, cx - ext) - yaw   # < 0
    image = world.sense()[name].image
    assert image.shape == (1, CFG.robot["camera"]["pixels"], 3) and image.dtype == np.uint8
    n = image.shape[1]
    fov = math.radians(CFG.robot["camera"]["fov_deg"])
    shading = CFG.world["arena"]["shading"]
    colour = np.array(lm["colour"], dtype=float)
    seen = 0
    for i in range(n):
        bearing = fov / 2 - (i + 0.5) * fov / n
        px = image[0, i].astype(float)
        if b_south + 1e-3 < bearing < b_east - 1e-3:
            shade = shading["east"] if bearing > 0 else shading["south"]
            assert np.abs(px - colour * shade).max() <= 1.0, (i, px)
            seen += 1
        elif bearing > b_east + 1e-3 or bearing < b_south - 1e-3:
            assert np.abs(px - colour * shading["east"]).max() > 20 and np.abs(px - colour * shading["south"]).max() > 20
    assert seen >= 15  # 28 degrees of a 90 degree, 60 pixel view


def test_camera_sees_the_other_robot_and_the_feeder_state():
    world = make(robots=2, camera={"noise_sd": 0.0})
    a, b = world.names
    fx, fy = CFG.world["feeder"]["position"]
    world.set_pose(a, fx + 0.3, fy, math.pi)  # looking west at the feeder
    world.set_pose(b, 0.4, -0.5, 0.0)
    mid = CFG.robot["camera"]["pixels"] // 2
    img = world.sense()[a].image[0]
    assert list(img[mid]) == CFG.world["feeder"]["colour_full"]
    world.feeder.full = False
    world._readings = None
    assert list(world.sense()[a].image[0][mid]) == CFG.world["feeder"]["colour_empty"]
    world.set_pose(b, fx + 0.15, fy, 0.0)  # between a and the feeder
    img = world.sense()[a].image[0]
    colour_b = next(s["colour"] for s in CFG.world["robots"] if s["name"] == b)
    assert list(img[mid]) == colour_b


# ------------------------------------------------------------------ determinism

def _wander(world, ticks):
    """A sensor-driven controller, so sensor noise feeds back into the trajectory."""
    for _ in range(ticks):
        cmds = {}
        for name, r in world.sense().items():
            blocked = np.min(r.ir_range[1:5]) < 0.03
            cmds[name] = (0.0, 2.0) if blocked else (0.15, 0.1 * (r.image[0, :30].mean() - r.image[0, 30:].mean()) / 255)
        world.step(cmds)
    return world.trajectory_sha256()


def test_same_seed_bit_identical_trajectory_different_seed_differs():
    h1 = _wander(make(robots=2, seed=11), 400)
    h2 = _wander(make(robots=2, seed=11), 400)
    h3 = _wander(make(robots=2, seed=12), 400)
    assert h1 == h2 and h1 != h3
    # A reset of a used world reproduces the fresh world's trace, and time stays monotonic.
    world = make(robots=2, seed=5)
    _wander(world, 50)
    last = world.tick
    world.reset(11)
    assert world.start_tick == last + 1
    assert _wander(world, 400) == h1


def test_noise_drawn_ahead_on_a_thread_is_the_same_noise():
    """NoiseStreams(prefetch=True) gives the draws of the plain one, block after block."""
    from khepera_sim.noise import NoiseStreams

    def streams(prefetch):
        return NoiseStreams([np.random.default_rng(s) for s in (3, 4)], (5,), block=4, prefetch=prefetch)
    plain, ahead = streams(False), streams(True)
    for tick in range(19):                      # several blocks
        ask = [0, 1] if tick < 11 else [1]      # and a stream that is no longer read
        assert np.array_equal(plain.next(ask), ahead.next(ask))
    a = World(CFG, robots=2, seed=5, noise_prefetch=False)
    b = World(CFG, robots=2, seed=5, noise_prefetch=True)
    for _ in range(600):
        ra, rb = a.sense(), b.sense()
        assert all(np.array_equal(ra[n].image, rb[n].image) and np.array_equal(ra[n].ir_value, rb[n].ir_value)
                   for n in ra)
        a.step({n: (0.1, 0.4) for n in a.names})
        b.step({n: (0.1, 0.4) for n in b.names})
    assert a.trajectory_sha256() == b.trajectory_sha256()
