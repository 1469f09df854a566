"""The compiled sensing kernels (khepera_sim.raycast) against a slow, obviously correct
reference: one pymunk segment query per ray on the same scene, colours from the config."""
import math

import numpy as np
import pymunk
import pytest

from khepera_sim import raycast
from khepera_sim.config import load_config
from khepera_sim.noise import NoiseStream, NoiseStreams
from khepera_sim.world import World, _shading_key

NOISE_FREE = {"camera": {"noise_sd": 0.0}, "ir": {"noise_sd": 0.0}}
QUERY_LENGTH = 3.0  # longer than the arena's diagonal


def _reference_space(world, poses):
    """Query-only pymunk space: the kernel's segments, the feeder, one circle per robot.

    Returns (space, shapes) with shapes[j] the shape of kernel object j.
    """
    space = pymunk.Space()
    shapes = [pymunk.Segment(space.static_body, (ax, ay), (ax + ex, ay + ey), 0.0)
              for ax, ay, ex, ey in world.segments]
    shapes.append(pymunk.Circle(space.static_body, world.feeder.radius, world.feeder.position))
    for i, (x, y, _) in enumerate(poses):
        circle = pymunk.Circle(space.static_body, world.robots[i].radius, (x, y))
        circle.filter = pymunk.ShapeFilter(group=i + 1)  # a robot's own query skips it
        shapes.append(circle)
    space.add(*shapes)
    return space, shapes


def _reference_colour(world, obj, point, normal):
    """What the camera should see at `point` on kernel object `obj`, from world.yaml."""
    wcfg = world.wcfg
    n_seg = len(world.segments)
    if obj >= n_seg + 1:
        return world.robots[obj - n_seg - 1].colour
    if obj == n_seg:
        return np.array(wcfg["feeder"]["colour_full" if world.feeder.full else "colour_empty"], dtype=float)
    arena = wcfg["arena"]
    if obj < 4:  # the four wall faces: landmark panel near a corner, else the wall colour
        name = _shading_key(*normal)  # the face seen from inside looks back at the robot
        colour = np.array(arena["wall_colour"], dtype=float)
        for lm in wcfg["landmarks"]:
            along = np.abs(np.asarray(lm["corner"]) - point)
            # On this wall and within `extent` of the landmark's corner along it.
            if min(along) < 1e-9 and max(along) <= lm["extent"]:
                colour = np.array(lm["colour"], dtype=float)
        return colour * arena["shading"][name]
    ob = wcfg["obstacles"][(obj - 4) // 4]
    return np.array(ob["colour"], dtype=float) * arena["shading"][_shading_key(*normal)]


def _reference_rays(world, poses):
    """Per robot and ray (camera rays then IR rays), by pymunk queries: arrays (n, K) of the
    hit distance (inf: none), the hit object, whether the hit is ambiguous (a ray through a
    segment's end point may be reported on either segment there), and (n, K, 3) colours."""
    space, shapes = _reference_space(world, poses)
    index = {id(s): j for j, s in enumerate(shapes)}
    seg = world.segments
    ends = np.vstack((seg[:, :2], seg[:, :2] + seg[:, 2:]))
    shape = (len(poses), len(world._ray_bearings))
    t, obj, ambiguous = np.full(shape, np.inf), np.full(shape, raycast.MISS), np.zeros(shape, dtype=bool)
    colour = np.zeros(shape + (3,))
    for i, (x, y, yaw) in enumerate(poses):
        for k, bearing in enumerate(world._ray_bearings):
            a = yaw + bearing
            end = (x + QUERY_LENGTH * math.cos(a), y + QUERY_LENGTH * math.sin(a))
            info = space.segment_query_first((x, y), end, 0.0, pymunk.ShapeFilter(group=i + 1))
            if info is None:
                continue
            point = np.array(info.point)
            t[i, k] = info.alpha * QUERY_LENGTH
            obj[i, k] = index[id(info.shape)]
            ambiguous[i, k] = np.min(np.abs(ends - point).sum(axis=1)) < 1e-7
            colour[i, k] = _reference_colour(world, obj[i, k], point, tuple(info.normal))
    return t, obj, ambiguous, colour


def _free_pose(rng, world, others=()):
    """A random pose inside the arena, off the obstacles, the feeder and the other robots."""
    half = world.wcfg["arena"]["size"] / 2.0
    r = world.robots[0].radius
    while True:
        x, y = rng.uniform(-half + r, half - r, 2)
        if any(math.hypot(x - o[0], y - o[1]) < 2 * r + 1e-3 for o in others):
            continue
        if math.hypot(x - world.feeder.position[0], y - world.feeder.position[1]) < r + world.feeder.radius:
            continue
        inside = False
        for poly in world._obstacle_polys:
            lo, hi = poly.min(axis=0) - r, poly.max(axis=0) + r
            inside |= bool(np.all((lo <= (x, y)) & ((x, y) <= hi)))
        if not inside:
            # Mostly random headings; some that make one ray exactly axis-parallel (x/0 in the kernel).
            yaw = rng.uniform(-math.pi, math.pi) if rng.random() < 0.7 else -float(rng.choice(world._ray_bearings))
            return (float(x), float(y), yaw)


def _cast(world, poses, n_cone=None):
    n_cone = world.camera.pixels if n_cone is None else n_cone   # the camera's rays: culled
    n, k = len(poses), len(world._ray_bearings)
    t, hit, s = np.empty((n, k)), np.empty((n, k), dtype=np.int64), np.empty((n, k))
    raycast.cast(np.array(poses), world._ray_bearings, n_cone, world.segments, world._feeder_geometry,
                 world.robots[0].radius, t, hit, s)
    return t, hit, s


@pytest.mark.parametrize("robots", [1, 2])
def test_cast_matches_pymunk_queries_on_random_poses(robots):
    world = World(load_config(robot_overrides=NOISE_FREE), robots=robots, seed=0)
    rng = np.random.default_rng(robots)
    checked = 0
    for trial in range(20):
        poses = []
        for _ in range(robots):
            poses.append(_free_pose(rng, world, poses))
        t, hit, _ = _cast(world, poses)
        t_ref, obj, ambiguous, _ = _reference_rays(world, poses)
        assert np.array_equal(np.isinf(t), np.isinf(t_ref))
        assert np.all(hit[np.isinf(t)] == raycast.MISS)
        assert np.allclose(t[~np.isinf(t)], t_ref[~np.isinf(t)], rtol=0.0, atol=1e-9)
        assert np.array_equal(hit[~ambiguous], obj[~ambiguous]), poses
        checked += np.count_nonzero(~ambiguous)
    assert checked > 0.95 * 20 * robots * len(world._ray_bearings)  # the ambiguous rays are rare


def test_culling_the_camera_wedge_changes_no_result():
    # Objects outside the camera's wedge are not tested against its rays (raycast.cast):
    # the same distances, objects and segment parameters, bit for bit, as testing every
    # object against every ray (n_cone=0), also for robots close to each other, to the
    # feeder and to the walls.
    world = World(load_config(robot_overrides=NOISE_FREE), robots=2, seed=0)
    rng = np.random.default_rng(11)
    half = world.wcfg["arena"]["size"] / 2.0
    r = world.robots[0].radius
    feeder = np.asarray(world.feeder.position)
    for trial in range(1000):
        xy = rng.uniform(-half + r, half - r, (2, 2))
        if trial % 3 == 0:
            xy[0] = feeder + rng.uniform(-0.15, 0.15, 2)
        if trial % 4 == 0:
            xy[1] = xy[0] + rng.uniform(-0.1, 0.1, 2)
        yaw = rng.uniform(-4.0, 4.0, 2)
        if trial % 5 == 0:    # a wedge edge along an axis
            yaw[0] = rng.choice([0.0, 0.5, -0.5, 1.0]) * math.pi - world.camera.fov / 2.0
        poses = [(xy[i, 0], xy[i, 1], yaw[i]) for i in range(2)]
        culled, full = _cast(world, poses), _cast(world, poses, n_cone=0)
        for a, b in zip(culled, full):
            assert np.array_equal(a, b, equal_nan=True), poses


@pytest.mark.parametrize("feeder_full", [True, False])
def test_sense_colours_and_ir_distances_match_the_reference(feeder_full):
    world = World(load_config(robot_overrides=NOISE_FREE), robots=2, seed=0)
    world.feeder.full = feeder_full
    n_px = world.camera.pixels
    rng = np.random.default_rng(7)
    landmark_pixels = robot_pixels = 0
    for trial in range(12):
        poses = []
        for name in world.names:
            poses.append(_free_pose(rng, world, poses))
            world.set_pose(name, *poses[-1])
        readings = world.sense()
        t_ref, obj, ambiguous, colour = _reference_rays(world, [r.pose for r in world.robots])
        for i, name in enumerate(world.names):
            sure = ~ambiguous[i, :n_px]
            image = readings[name].image[0].astype(float)
            assert np.array_equal(image[sure], np.rint(colour[i, :n_px][sure])), (name, poses[i])
            robot_pixels += np.count_nonzero(obj[i, :n_px][sure] > len(world.segments))
            landmark_pixels += sum(o < 4 and not np.allclose(c / c.max(), 1.0)
                                   for o, c in zip(obj[i, :n_px][sure], colour[i, :n_px][sure]))
            ir_ref = t_ref[i, n_px:] - world.robots[i].radius
            assert readings[name].ir_distance == pytest.approx(ir_ref, abs=1e-9)
            # Noise-free IR: the documented curve of the true distance.
            assert readings[name].ir_value == pytest.approx(world.ir.value(ir_ref), rel=1e-9, abs=1e-9)
    assert landmark_pixels > 0 and robot_pixels > 0  # the random poses saw both


def test_a_ray_parallel_to_a_wall_is_not_an_error_and_misses_it():
    world = World(load_config(robot_overrides=NOISE_FREE), robots=1, seed=0)
    # Turned so that ray k looks exactly along +x: sin(0) = 0, parallel to the north and
    # south faces (a zero denominator in the kernel).
    k = world.camera.pixels + 2
    t, hit, _ = _cast(world, [(-0.6, 0.0, -world._ray_bearings[k])])
    half = world.wcfg["arena"]["size"] / 2.0
    assert t[0, k] == pytest.approx(half + 0.6)  # hits the east face straight on
    assert hit[0, k] == 1                         # segment 1: the east face


def test_noise_streams_equal_separate_streams_across_blocks_and_subsets():
    seeds = np.random.SeedSequence(5).spawn(2)
    joint = NoiseStreams([np.random.default_rng(s) for s in seeds], (4,), block=3)
    alone = [NoiseStream(np.random.default_rng(s), (4,), block=3) for s in seeds]
    for tick in range(7):
        rows = joint.next([0, 1])
        assert np.array_equal(rows, np.array([a.next() for a in alone]))
    # Only stream 1 asked for (stream 0 finished): stream 1 goes on unchanged.
    for tick in range(4):
        assert np.array_equal(joint.next([1]), alone[1].next()[None])
