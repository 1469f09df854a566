"""Localization tests: known-point features, resection, rejection, accuracy.

Two image sources: the small synthetic renderer of test_vision.py (contract geometry, can
also render a higher-resolution or area-sampled camera) and the simulator's own renderer
(khepera_sim.world.World), used directly.

Accuracy note: with the contract camera (60 point-sampled pixels over 90 deg, 1.5 deg per
pixel) every edge bearing is only known to within +-half a pixel, and one image usually
shows one panel (3 points, no redundancy). The position fix is then typically 2-5 cm off;
< 3 cm / < 3 deg over all localized poses needs a finer camera (tested at 240 px below).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from paper_trees import localization as L
from paper_trees import vision as V
from test_vision import CAMERA, load_world, render, true_bearing

PIX = math.pi / 2 / 60


def _free_pose(rng, world, margin=0.72):
    while True:
        x, y = rng.uniform(-margin, margin, 2)
        clear = all(max(abs(x - ob["centre"][0]), abs(y - ob["centre"][1])) >= 0.16 for ob in world["obstacles"])
        fx, fy = world["feeder"]["position"]
        if clear and math.hypot(x - fx, y - fy) > 0.06:
            return x, y, rng.uniform(-math.pi, math.pi)


def _errors(r, pose):
    e = math.hypot(r["x"] - pose[0], r["y"] - pose[1])
    ye = math.degrees(abs((r["yaw"] - pose[2] + math.pi) % (2 * math.pi) - math.pi))
    return e, ye


# ---------------------------------------------------------------- helpers and resection

def test_bearing_helpers():
    pose = {"x": 0.0, "y": 0.0, "yaw": math.pi / 2}
    assert L.bearing_to(pose, (0.0, 1.0)) == pytest.approx(0.0)
    assert L.bearing_to(pose, (-1.0, 0.0)) == pytest.approx(math.pi / 2)
    assert L.bearing_to((0, 0, 0), (-1.0, -1e-9)) == pytest.approx(-math.pi, abs=1e-6) or \
        L.bearing_to((0, 0, 0), (-1.0, -1e-9)) == pytest.approx(math.pi, abs=1e-6)
    assert L.in_field_of_view(pose, (0.3, 1.0), math.pi / 2)
    assert not L.in_field_of_view(pose, (1.0, 0.3), math.pi / 2)
    assert not L.in_field_of_view(pose, (0.9, 1.0), math.pi / 2, margin=0.1)


@pytest.mark.parametrize("n", [3, 4, 6])
def test_resection_exact_on_noiseless_bearings(n):
    rng = np.random.default_rng(n)
    for _ in range(50):
        pose = np.array([*rng.uniform(-0.6, 0.6, 2), rng.uniform(-math.pi, math.pi)])
        P = rng.uniform(-0.75, 0.75, (n, 2))
        if np.min(np.linalg.norm(P - pose[:2], axis=1)) < 0.1:
            continue
        beta = np.array([L.bearing_to(pose, p) for p in P])
        sol = L.resect(beta, P)
        assert sol is not None
        est, r, _ = sol
        cond = np.linalg.cond(sol[2])
        if cond > 1e6:      # three points on a circle through the robot: degenerate
            continue
        assert np.allclose(est[:2], pose[:2], atol=1e-6)
        assert abs((est[2] - pose[2] + math.pi) % (2 * math.pi) - math.pi) < 1e-6
        assert np.max(np.abs(r)) < 1e-9


# ---------------------------------------------------------------- features (synthetic)

def test_features_of_a_full_panel():
    world = load_world()
    pose = (0.2, 0.45, math.pi / 4 - 0.1)         # facing the north-east panel, unoccluded
    img = render(world, pose, rng=np.random.default_rng(0))
    feats = L.find_features(img, world, CAMERA)
    kinds = {(f[2], f[3]) for f in feats}
    assert kinds == {("left_end", "north_east"), ("corner", "north_east"), ("right_end", "north_east")}
    for u, p, _, _ in feats:
        assert abs(V.bearing_of_u(u, 60, math.pi / 2) - true_bearing(pose, p)) <= 0.5 * PIX + 1e-9


@pytest.mark.parametrize("seed", range(6))
def test_no_false_features_with_occluders(seed):
    """Every feature found is a true known point (bearing within half a pixel), even with
    the obstacles, the feeder and another robot in the scene cutting panels."""
    world = load_world()
    rng = np.random.default_rng(1000 + seed)
    colour = world["robots"][0]["colour"]
    found = 0
    for _ in range(60):
        pose = _free_pose(rng, world)
        other = np.clip(np.array(pose[:2]) + rng.uniform(-0.4, 0.4, 2), -0.7, 0.7)
        img = render(world, pose, rng=rng, robots=[(*other, colour)], feeder_full=bool(seed % 2))
        for u, p, kind, _ in L.find_features(img, world, CAMERA):
            found += 1
            assert abs(V.bearing_of_u(u, 60, math.pi / 2) - true_bearing(pose, p)) <= 0.5 * PIX + 1e-9, (pose, kind, p)
    assert found > 30


@pytest.mark.parametrize("other, hidden", [((0.42, 0.42), "corner"), ((0.35, 0.45), "left_end"),
                                           ((0.45, 0.35), "right_end")])
def test_occluded_feature_is_not_used(other, hidden):
    """Another robot in front of one feature of the north-east panel: that feature is
    dropped (its neighbour is the robot, not wall grey / the other panel half), the rest
    are kept."""
    world = load_world()
    pose = (0.3, 0.3, math.pi / 4)
    colour = world["robots"][0]["colour"]
    img = render(world, pose, rng=np.random.default_rng(2), robots=[(*other, colour)], obstacles=False)
    assert "robot:khepera1" in V.classify(img, world, CAMERA)
    feats = L.find_features(img, world, CAMERA)
    kinds = {f[2] for f in feats}
    assert hidden not in kinds and len(kinds) == 2
    for u, p, kind, _ in feats:
        assert abs(V.bearing_of_u(u, 60, math.pi / 2) - true_bearing(pose, p)) <= 0.5 * PIX + 1e-9


def test_none_facing_plain_wall():
    world = load_world()
    for pose in [(0.4, 0.0, 0.0), (0.0, -0.4, -math.pi / 2), (-0.4, 0.1, math.pi), (0.0, 0.4, math.pi / 2)]:
        img = render(world, pose, rng=np.random.default_rng(3))
        assert L.find_features(img, world, CAMERA) == []
        assert L.localize(img, world, CAMERA) is None


def test_none_outside_or_ill_conditioned_is_rejected():
    world = load_world()
    # Only three points, robot on the circle through them (the classic danger circle):
    # the corner of NE panel circle has centre (0.6, 0.6), radius 0.212.
    pose = (0.6 - 0.15, 0.6 - 0.15, math.pi / 4)
    img = render(world, pose, rng=np.random.default_rng(4))
    assert L.localize(img, world, CAMERA) is None


def test_moved_landmarks_user_world():
    """A user's world with other colours, longer panels and a missing landmark."""
    world = load_world()
    world["landmarks"] = [lm for lm in world["landmarks"] if lm["name"] != "south_west"]
    for lm in world["landmarks"]:
        lm["extent"] = 0.4
    world["landmarks"][0]["colour"] = [20, 200, 200]
    pose = (0.3, 0.3, math.pi / 4)
    img = render(world, pose, rng=np.random.default_rng(5), obstacles=False)
    feats = L.find_features(img, world, CAMERA)
    assert len(feats) == 3
    for u, p, _, _ in feats:
        assert abs(V.bearing_of_u(u, 60, math.pi / 2) - true_bearing(pose, p)) <= 0.5 * PIX + 1e-9
    # The unmarked south-west corner is a known point too (grey/grey shading step).
    pose = (-0.3, -0.3, -3 * math.pi / 4)
    img = render(world, pose, rng=np.random.default_rng(6), obstacles=False)
    feats = L.find_features(img, world, CAMERA)
    assert [f[2] for f in feats] == ["plain_corner"]
    assert abs(V.bearing_of_u(feats[0][0], 60, math.pi / 2) - true_bearing(pose, (-0.75, -0.75))) <= 0.5 * PIX + 1e-9


# ---------------------------------------------------------------- accuracy (synthetic)

def _accuracy(world, camera, n, seed, supersample=1, **kw):
    rng = np.random.default_rng(seed)
    errs, tried = [], 0
    for _ in range(n):
        pose = _free_pose(rng, world)
        img = render(world, pose, camera=camera, rng=rng, supersample=supersample)
        if len(L.find_features(img, world, camera)) >= 3:
            tried += 1
        r = L.localize(img, world, camera, **kw)
        if r is not None:
            errs.append((*_errors(r, pose), r["std_xy"]))
    return np.array(errs), tried


def test_accuracy_contract_camera_synthetic():
    world = load_world()
    errs, tried = _accuracy(world, CAMERA, 250, 7)
    assert tried > 80 and len(errs) > 0.25 * tried
    pos, yaw, std = errs.T
    # Limited by the 1.5 deg pixels: cm-level, consistent with the predicted std.
    assert np.percentile(pos, 50) < 0.035 and np.percentile(pos, 90) < 0.07
    assert np.percentile(yaw, 90) < 4.0
    assert np.mean(pos < 3 * std + 0.01) > 0.95


def test_accuracy_tight_gate_fine_camera_synthetic():
    """With 240 px (0.375 deg) the same code gives < 3 cm and < 3 deg on 85 % of its default
    fixes, and on every fix whose predicted std is <= 1 cm."""
    world = load_world()
    camera = dict(CAMERA, pixels=240)
    errs, tried = _accuracy(world, camera, 120, 8)
    assert len(errs) > 0.5 * tried
    pos, yaw, std = errs.T
    assert np.mean((pos < 0.03) & (yaw < 3.0)) > 0.85
    tight = std <= 0.01
    assert tight.sum() >= 5
    assert np.all(pos[tight] < 0.03) and np.all(yaw[tight] < 3.0)


# ---------------------------------------------------------------- the simulator's renderer

def _real_world(pixels=60):
    from khepera_sim.config import load_config
    from khepera_sim.world import World
    cfg = load_config(robot_overrides={"camera": {"pixels": pixels}})
    return World(cfg, robots=1, seed=0), cfg


def _real_image(w, pose, seed):
    # reset() draws a fresh noise stream; then put the robot at the test pose.
    w.reset(seed=seed)
    w.set_pose(w.names[0], *pose)
    return w.sense()[w.names[0]].image


def real_accuracy(n=500, pixels=60, seed=1, **kw):
    """Localize over n random poses with the simulator's renderer: dict of statistics."""
    w, cfg = _real_world(pixels)
    world, cam = cfg.world, cfg.robot["camera"]
    rng = np.random.default_rng(seed)
    rows, false_features = [], 0
    for i in range(n):
        pose = _free_pose(rng, world)
        img = _real_image(w, pose, i)
        feats = L.find_features(img, world, cam)
        fov = math.radians(cam["fov_deg"])
        for u, p, _, _ in feats:
            if abs(V.bearing_of_u(u, pixels, fov) - true_bearing(pose, p)) > 0.5 * fov / pixels + 1e-9:
                false_features += 1
        r = L.localize(img, world, cam, **kw)
        rows.append((len(feats), *(_errors(r, pose) if r else (np.nan, np.nan))))
    rows = np.array(rows)
    ok = ~np.isnan(rows[:, 1])
    return {"n": n, "visible3": float(np.mean(rows[:, 0] >= 3)), "success": float(ok.mean()),
            "false_features": false_features, "pos": rows[ok, 1], "yaw": rows[ok, 2]}


def test_real_renderer_matches_contract():
    w, cfg = _real_world()
    world, cam = cfg.world, cfg.robot["camera"]
    pose = (0.2, 0.45, math.pi / 4 - 0.1)
    img = _real_image(w, pose, 0)
    assert img.shape == (1, cam["pixels"], 3) and img.dtype == np.uint8
    feats = L.find_features(img, world, cam)
    assert {f[2] for f in feats} == {"left_end", "corner", "right_end"}
    r = L.localize(img, world, cam)
    assert r is not None and r["points"] == 3
    # Three points, no redundancy: the error must lie within the fix's own predicted spread
    # (which depends on the configured pixels and field of view), and under 8 cm.
    error = _errors(r, pose)[0]
    assert error < 3 * r["std_xy"] + 0.005 and error < 0.08


def test_real_renderer_feeder_and_robot_bearings():
    w, cfg = _real_world()
    world, cam = cfg.world, cfg.robot["camera"]
    fx, fy = world["feeder"]["position"]
    rng = np.random.default_rng(3)
    checked = 0
    for i in range(40):
        # The north-west quadrant: nothing stands between the robot and the feeder.
        x, y = rng.uniform(-0.7, -0.3), rng.uniform(-0.1, 0.45)
        pose = (x, y, math.atan2(fy - y, fx - x) + rng.uniform(-0.5, 0.5))
        img = _real_image(w, pose, i)
        f = V.find_feeder(img, world, cam)
        assert f is not None and f["full"]
        if not f["clipped"]:
            # Within one pixel of the configured camera (the run's two edges are each
            # known to about half a pixel).
            pixel = math.radians(cam["fov_deg"]) / cam["pixels"]
            assert abs(f["bearing"] - true_bearing(pose, (fx, fy))) <= pixel + 1e-9
            checked += 1
    assert checked > 20


def test_real_renderer_localization_accuracy():
    s = real_accuracy(n=300)
    assert s["false_features"] == 0
    assert s["success"] > 0.1
    assert np.percentile(s["pos"], 50) < 0.035 and np.percentile(s["pos"], 90) < 0.07
    assert np.percentile(s["yaw"], 90) < 4.0


if __name__ == "__main__":      # python test/test_localization.py [n] [pixels]: the report
    import sys
    import time
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 500
    px = int(sys.argv[2]) if len(sys.argv) > 2 else 60
    s = real_accuracy(n=n, pixels=px)
    print(f"simulator renderer, {px} px, {n} random poses: >=3 points visible {s['visible3']:.3f}, "
          f"localized {s['success']:.3f}, false features {s['false_features']}")
    print("  position error [m]  p50/p90/p95/p99/max", np.percentile(s["pos"], [50, 90, 95, 99, 100]).round(4))
    print("  heading error [deg] p50/p90/p95/p99/max", np.percentile(s["yaw"], [50, 90, 95, 99, 100]).round(2))
    print("  fixes < 3 cm and < 3 deg:", f"{np.mean((s['pos'] < 0.03) & (s['yaw'] < 3)):.3f}")
    w, cfg = _real_world(px)
    imgs = [_real_image(w, _free_pose(np.random.default_rng(k), cfg.world), k) for k in range(200)]
    t0 = time.perf_counter()
    for img in imgs:
        L.localize(img, cfg.world, cfg.robot["camera"])
    print(f"  localize(): {(time.perf_counter() - t0) / len(imgs) * 1e3:.3f} ms per call (mean of 200)")
