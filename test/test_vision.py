"""Vision tests: colour classes under shading and noise, runs, feeder/robot/landmark finders.

Images come from a tiny synthetic renderer below (walls + landmark panels + per-wall
shading + feeder + robots + box obstacles, one ray per pixel), which follows the camera
contract in docs and config/khepera.yaml; test_camera_real.py-style checks against the
simulator's own renderer live in test_localization.py.
"""
from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from paper_trees import vision

WORLD_PATH = Path(__file__).resolve().parents[1] / "src" / "khepera_sim" / "defaults" / "world.yaml"
CAMERA = {"pixels": 60, "fov_deg": 90.0, "noise_sd": 3.0}


def load_world():
    """The default world (a fresh copy: tests may move things)."""
    return yaml.safe_load(WORLD_PATH.read_text())


# ---------------------------------------------------------------- synthetic renderer

def scene(world, robots=None, feeder_full=True, obstacles=True):
    """Segments (a, b, colour) and circles (centre, r, colour) of the world, already shaded.

    Walls are split into panel pieces (landmark colour within `extent` of its corner) and
    plain grey, all times the wall's shading. Box faces get a face-orientation shading.
    `robots`: list of (x, y, colour) of other robots (radius 0.0275).
    """
    h = world["arena"]["size"] / 2.0
    sh = world["arena"]["shading"]
    grey = np.array(world["arena"]["wall_colour"], float)
    walls = {"north": ((-h, h), (h, h)), "east": ((h, h), (h, -h)),
             "south": ((h, -h), (-h, -h)), "west": ((-h, -h), (-h, h))}
    segs = []
    for name, (a, b) in walls.items():
        a, b = np.array(a), np.array(b)
        L = np.linalg.norm(b - a)
        d = (b - a) / L
        cuts = [(0.0, L, grey)]
        for lm in world["landmarks"]:
            c = np.array(lm["corner"], float)
            for t0 in (0.0, L):
                if np.allclose(a + t0 * d, c):
                    lo, hi = (0.0, lm["extent"]) if t0 == 0.0 else (L - lm["extent"], L)
                    cuts.append((lo, hi, np.array(lm["colour"], float)))
        # Paint: later (panel) pieces over the grey base, as a fine 1-D partition.
        ts = sorted({0.0, L, *[x for c in cuts for x in c[:2]]})
        for t0, t1 in zip(ts[:-1], ts[1:]):
            mid = 0.5 * (t0 + t1)
            colour = grey
            for lo, hi, col in cuts[1:]:
                if lo <= mid <= hi:
                    colour = col
            segs.append((a + t0 * d, a + t1 * d, colour * sh[name]))
    if obstacles:
        for ob in world["obstacles"]:
            c = np.array(ob["centre"], float)
            sx, sy = ob["size"][0] / 2, ob["size"][1] / 2
            cy, syaw = math.cos(ob["yaw"]), math.sin(ob["yaw"])
            R = np.array([[cy, -syaw], [syaw, cy]])
            corners = [c + R @ np.array(p) for p in ((sx, sy), (-sx, sy), (-sx, -sy), (sx, -sy))]
            for i in range(4):
                a, b = corners[i], corners[(i + 1) % 4]
                normal_angle = math.atan2(b[0] - a[0], -(b[1] - a[1]))
                f = 0.75 + 0.2 * math.cos(normal_angle - 0.8)
                segs.append((a, b, np.array(ob["colour"], float) * f))
    circles = []
    fd = world["feeder"]
    circles.append((np.array(fd["position"], float), fd["radius"],
                    np.array(fd["colour_full" if feeder_full else "colour_empty"], float) * 0.9))
    for x, y, col in robots or []:
        circles.append((np.array([x, y], float), 0.0275, np.array(col, float) * 0.9))
    return segs, circles


def render(world, pose, camera=CAMERA, rng=None, robots=None, feeder_full=True, obstacles=True,
           noise=None, supersample=1):
    """1 x W x 3 uint8 image seen from pose (x, y, yaw) by ray casting from the robot centre.

    One ray per pixel centre (the contract), or the mean of `supersample` rays spread over
    each pixel (an area-sampled, anti-aliased camera).
    """
    W, fov = camera["pixels"], math.radians(camera["fov_deg"])
    noise = camera["noise_sd"] if noise is None else noise
    segs, circles = scene(world, robots, feeder_full, obstacles)
    x, y, yaw = pose
    o = np.array([x, y])
    n = W * supersample
    out = np.zeros((n, 3))
    for i, b in enumerate(vision.column_bearings(n, fov)):
        d = np.array([math.cos(yaw + b), math.sin(yaw + b)])
        best, col = np.inf, np.zeros(3)
        for a, e, c in segs:
            ev = e - a
            den = d[0] * ev[1] - d[1] * ev[0]
            if abs(den) < 1e-12:
                continue
            w = a - o
            t = (w[0] * ev[1] - w[1] * ev[0]) / den
            s = (w[0] * d[1] - w[1] * d[0]) / den
            if 1e-9 < t < best and -1e-12 <= s <= 1 + 1e-12:
                best, col = t, c
        for cc, r, c in circles:
            f = o - cc
            bb = f @ d
            disc = bb * bb - (f @ f - r * r)
            if disc >= 0:
                t = -bb - math.sqrt(disc)
                if 1e-9 < t < best:
                    best, col = t, c
        out[i] = col
    out = out.reshape(W, supersample, 3).mean(axis=1)
    if rng is not None and noise > 0:
        out = out + rng.normal(0.0, noise, out.shape)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8).reshape(1, W, 3)


def true_bearing(pose, point):
    """Exact bearing of a world point seen from pose."""
    a = math.atan2(point[1] - pose[1], point[0] - pose[0]) - pose[2]
    return (a + math.pi) % (2 * math.pi) - math.pi


# ---------------------------------------------------------------- tests

def test_column_bearings_contract():
    b = vision.column_bearings(60, math.pi / 2)
    assert b[0] == pytest.approx(math.pi / 4 - 0.5 * math.pi / 120)
    assert b[-1] == pytest.approx(-math.pi / 4 + 0.5 * math.pi / 120)
    assert np.all(np.diff(b) < 0)
    assert vision.camera_params(CAMERA) == (60, pytest.approx(math.pi / 2), 3.0)
    assert vision.camera_params({"camera": CAMERA})[0] == 60
    assert vision.camera_params((30, 1.0))[:2] == (30, 1.0)


def test_classification_under_shading_and_noise():
    world = load_world()
    pal = vision.palette(world, 3.0)
    rng = np.random.default_rng(1)
    cases = [(world["arena"]["wall_colour"], "wall", list(world["arena"]["shading"].values()))]
    for lm in world["landmarks"]:
        cases.append((lm["colour"], "landmark:" + lm["name"], list(world["arena"]["shading"].values())))
    solid = [0.5, 0.7, 0.9, 1.05]
    cases += [(world["feeder"]["colour_full"], "feeder_full", solid),
              (world["feeder"]["colour_empty"], "feeder_empty", solid),
              (world["robots"][0]["colour"], "robot:khepera1", solid),
              # A grey box face exactly as bright as a shaded wall is indistinguishable from it:
              # only faces brighter than the brightest wall are tested.
              (world["obstacles"][0]["colour"], "obstacle", [0.75, 0.9, 1.0])]
    for colour, label, factors in cases:
        for f in factors:
            px = np.array(colour, float) * f + rng.normal(0, 3.0, (400, 3))
            px = np.clip(np.rint(px), 0, 255).astype(np.uint8)
            cls = pal.classify(px)[0]
            got = np.array([pal.labels[c] if c >= 0 else "unknown" for c in cls])
            rate = np.mean(got == label)
            assert rate > 0.98, (label, f, rate, set(got))


def test_classification_custom_world_colours():
    world = load_world()
    world["landmarks"][0]["colour"] = [20, 200, 200]
    world["feeder"]["colour_full"] = [250, 250, 20]
    labels = vision.classify(np.array([[[20, 200, 200], [250, 250, 20], [150, 150, 150]]], np.uint8), world)
    assert labels == ["landmark:north_east", "feeder_full", "wall"]


def test_colour_runs_cover_panels():
    world = load_world()
    pose = (0.0, 0.0, math.pi / 4)          # facing the north-east corner
    img = render(world, pose, rng=np.random.default_rng(0), obstacles=False)
    runs = vision.colour_runs(img, world, CAMERA)
    labels = [r["label"] for r in runs]
    assert "landmark:north_east" in labels
    ne = [r for r in runs if r["label"] == "landmark:north_east"][0]
    left = true_bearing(pose, (0.45, 0.75))
    right = true_bearing(pose, (0.75, 0.45))
    pix = math.pi / 2 / 60
    assert abs(ne["bearing"] - 0.5 * (left + right)) < pix
    assert abs(ne["width"] - (left - right)) < 2 * pix


@pytest.mark.parametrize("seed", range(40))
def test_find_feeder_bearing_within_half_pixel(seed):
    world = load_world()
    rng = np.random.default_rng(100 + seed)
    fx, fy = world["feeder"]["position"]
    full = bool(seed % 2)
    for _ in range(100):
        x, y = rng.uniform(-0.65, 0.65, 2)
        dist = math.hypot(fx - x, fy - y)
        if dist < 0.1:
            continue
        yaw = math.atan2(fy - y, fx - x) + rng.uniform(-0.6, 0.6)
        pose = (x, y, yaw)
        img_clean = render(world, pose, feeder_full=full, obstacles=False)
        if vision.find_feeder(img_clean, world, CAMERA) is None:
            continue
        break
    img = render(world, pose, rng=rng, feeder_full=full, obstacles=False)
    f = vision.find_feeder(img, world, CAMERA)
    assert f is not None
    pix = math.pi / 2 / 60
    assert abs(f["bearing"] - true_bearing(pose, (fx, fy))) <= 0.5 * pix + 1e-9
    assert f["full"] == full
    if not f["clipped"]:
        true_w = 2 * math.asin(world["feeder"]["radius"] / dist)
        assert abs(f["width"] - true_w) <= 2 * pix
        assert f["distance_estimate"] == pytest.approx(dist, rel=1.0)


def test_no_feeder_when_not_in_view():
    world = load_world()
    img = render(world, (0.0, 0.0, -math.pi / 4), rng=np.random.default_rng(3))
    assert vision.find_feeder(img, world, CAMERA) is None


@pytest.mark.parametrize("seed", range(30))
def test_find_robot_bearing_within_half_pixel(seed):
    world = load_world()
    colour = world["robots"][0]["colour"]
    rng = np.random.default_rng(500 + seed)
    x, y = rng.uniform(-0.6, 0.6, 2)
    ang = rng.uniform(-math.pi, math.pi)
    dist = rng.uniform(0.1, 0.6)
    ox, oy = np.clip([x + dist * math.cos(ang), y + dist * math.sin(ang)], -0.7, 0.7)
    pose = (x, y, ang + rng.uniform(-0.5, 0.5))
    img = render(world, pose, rng=rng, robots=[(ox, oy, colour)], obstacles=False)
    r = vision.find_robot(img, world, CAMERA, colour)
    pix = math.pi / 2 / 60
    if r is None:
        # Only acceptable if the robot is (nearly) outside the view.
        assert abs(true_bearing(pose, (ox, oy))) > math.pi / 4 - pix
        return
    if not r["clipped"]:
        assert abs(r["bearing"] - true_bearing(pose, (ox, oy))) <= 0.5 * pix + 1e-9
        d = math.hypot(ox - x, oy - y)
        assert r["distance_estimate"] == pytest.approx(d, rel=0.6)
    assert vision.find_robot(img, world, CAMERA, "khepera1") is not None


def test_find_robot_unknown_colour():
    world = load_world()
    pose = (0.0, 0.0, 0.0)
    img = render(world, pose, rng=np.random.default_rng(5), robots=[(0.3, 0.05, [20, 20, 240])],
                 obstacles=False)
    r = vision.find_robot(img, world, CAMERA, [20, 20, 240])
    assert r is not None
    assert abs(r["bearing"] - true_bearing(pose, (0.3, 0.05))) <= 0.5 * math.pi / 120 + 1e-9
    assert vision.find_robot(img, world, CAMERA, world["robots"][0]["colour"]) is None


def test_visible_landmarks_moved_world():
    world = load_world()
    # A user's world: other colours, longer panels.
    for lm in world["landmarks"]:
        lm["extent"] = 0.4
    world["landmarks"][1]["colour"] = [20, 200, 200]
    pose = (0.0, 0.0, -math.pi / 4)          # facing the south-east corner
    img = render(world, pose, rng=np.random.default_rng(7))
    vis = vision.visible_landmarks(img, world, CAMERA)
    assert set(vis) == {"south_east"}
    assert abs(vis["south_east"]["bearing"]) < math.pi / 120
    assert vis["south_east"]["width"] == pytest.approx(
        true_bearing(pose, (0.75, -0.35)) - true_bearing(pose, (0.35, -0.75)), abs=math.pi / 60)


def test_no_false_feeder_or_robot_on_plain_walls():
    world = load_world()
    rng = np.random.default_rng(11)
    false = 0
    for _ in range(300):
        pose = (rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-math.pi, math.pi))
        img = render(world, pose, rng=rng)
        f = vision.find_feeder(img, world, CAMERA)
        fx, fy = world["feeder"]["position"]
        if f is not None and abs(true_bearing(pose, (fx, fy))) > math.pi / 4 + 0.05:
            false += 1
        if vision.find_robot(img, world, CAMERA, world["robots"][0]["colour"]) is not None:
            false += 1
    assert false <= 3
