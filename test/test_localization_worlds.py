"""The position sense on generated worlds (rectangles, corner and wall panels), against the
simulator's camera: camera images at random free poses, localised from the world's map."""
import math

import numpy as np
import pytest

from khepera_sim.config import load_config
from khepera_sim.world import World
from khepera_sim.worldgen import free_grid, write_family
from paper_trees import vision
from paper_trees.localization import bearing_to, find_features, landmark_point, localize

POSES_PER_WORLD = 40


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


@pytest.fixture(scope="module")
def samples(tmp_path_factory):
    """Per pose: (world, truth, image, camera) over worlds 0-1 of seeds 100-105."""
    out = tmp_path_factory.mktemp("worlds")
    paths = [p for seed in range(100, 106) for p in write_family(seed, 2, str(out / str(seed)))]
    rows = []
    for path in paths:
        cfg = load_config(world_path=path)
        world = World(cfg, robots=1, seed=0)
        name = world.names[0]
        free, xs, ys = free_grid(cfg.world, cfg.robot["body"]["diameter"] / 2 + 0.005)
        cells = np.argwhere(free)
        rng = np.random.default_rng(len(rows))
        for k in rng.choice(len(cells), POSES_PER_WORLD, replace=False):
            i, j = cells[k]
            truth = (float(xs[j]), float(ys[i]), float(rng.uniform(-math.pi, math.pi)))
            world.set_pose(name, *truth)
            rows.append((cfg.world, truth, world.sense()[name].image, cfg.robot["camera"]))
    return rows


def test_the_generated_worlds_have_wall_panels_and_rectangles(samples):
    worlds = {id(w): w for w, *_ in samples}.values()
    assert any(w["arena"]["size"][0] != w["arena"]["size"][1] for w in worlds)
    assert sum("wall" in lm for w in worlds for lm in w["landmarks"]) >= 10


def test_every_known_point_found_is_where_the_map_says(samples):
    # No false known points: an occluder's edge or a noise step taken for a panel end or
    # corner would put a map point at the wrong bearing.
    found = 0
    for world, truth, image, camera in samples:
        width, fov = camera["pixels"], math.radians(camera["fov_deg"])
        for u, point, kind, _ in find_features(image, world, camera):
            measured = vision.bearing_of_u(u, width, fov)
            assert abs(_wrap(measured - bearing_to(truth, point))) <= 1.5 * fov / width, (kind, truth)
            found += 1
    assert found >= 2 * len(samples)           # measured: 3.8 points per image


def test_fixes_are_within_their_stated_uncertainty_or_unknown(samples):
    fixes = enough = enough_fixed = 0
    for world, truth, image, camera in samples:
        fix = localize(image, world, camera)
        seen = vision.visible_landmarks(image, world, camera)
        whole = sum(not v["clipped"] for v in seen.values())
        enough += whole >= 2
        if fix is None:
            continue
        fixes += 1
        enough_fixed += whole >= 2
        error = math.hypot(fix["x"] - truth[0], fix["y"] - truth[1])
        # Measured: at most 2.9 stated sigmas over 70 worlds x 60 poses.
        assert error <= 4 * fix["std_xy"] + 0.005, (truth, fix)
        assert abs(_wrap(fix["yaw"] - truth[2])) <= 4 * fix["std_yaw"] + 0.005, (truth, fix)
        assert error <= 0.2
    # With two whole panels in view, most poses are localised (measured: 75%).
    assert enough >= 100 and enough_fixed >= 0.6 * enough
    assert fixes >= 0.3 * len(samples)


def test_no_landmark_in_view_is_unknown(samples):
    blind = [(w, img, cam) for w, truth, img, cam in samples if not vision.visible_landmarks(img, w, cam)]
    assert blind
    assert all(localize(img, w, cam) is None for w, img, cam in blind)


def test_landmark_point_of_both_forms():
    world = {"arena": {"size": [2.0, 1.2]}, "landmarks": []}
    assert landmark_point({"corner": [1.0, -0.6]}, world) == (1.0, -0.6)
    assert landmark_point({"wall": "south", "at": 0.3}, world) == (0.3, -0.6)
    assert landmark_point({"wall": "west", "at": -0.2}, world) == (-1.0, -0.2)


def test_the_robots_reading_of_the_map_matches_the_simulators(samples):
    # localization keeps its own copy of the wall convention (the robot side does not
    # import the simulator): the panel ends it expects are where the simulator draws them.
    from khepera_sim.arena import half_extents, landmark_panels, wall_point
    from paper_trees.localization import LandmarkGeometry
    for world in {id(w): w for w, *_ in samples}.values():
        hx, hy = half_extents(world["arena"])
        panels = landmark_panels(world)
        for i, lm in enumerate(LandmarkGeometry(world).landmarks):
            mine = [p for p in panels if p.landmark == i]
            left = next(p for p in mine if p.wall == lm["left"])
            right = next(p for p in mine if p.wall == lm["right"])
            assert lm["left_end"] == pytest.approx(wall_point(left.wall, left.d0, hx, hy), abs=1e-9)
            assert lm["right_end"] == pytest.approx(wall_point(right.wall, right.d1, hx, hy), abs=1e-9)
