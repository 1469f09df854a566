"""World.sense() (the compiled kernels, noise included) against a plain reference on random
worlds of the family (khepera_sim.worldgen): one pymunk segment query per ray on a scene
built from the world file, colours from the file, the same noise draws, numpy's IR curve."""
import math

import numpy as np
import pymunk
import pytest

from khepera_sim import worldgen
from khepera_sim.arena import WALL_NAMES, box_corners, half_extents, landmark_panels, wall_face
from khepera_sim.config import DEFAULT_WORLD, load_config
from khepera_sim.world import World

REACH = 10.0       # longer than any arena's diagonal
EDGE = 1e-7        # rays this close to a corner or a panel edge may see either side


def _light(nx, ny):
    """Which wall's shading a face with outward normal n gets (the wall it looks at)."""
    if abs(ny) >= abs(nx):
        return "north" if ny < 0 else "south"
    return "east" if nx < 0 else "west"


class Reference:
    """The world file as a query-only pymunk scene; colour of any hit from the file."""

    def __init__(self, world: World):
        self.cfg, self.world = world.wcfg, world
        hx, hy = half_extents(self.cfg["arena"])
        self.space = pymunk.Space()
        body = self.space.static_body
        self.kind = {}
        self.corners = []
        for name in WALL_NAMES:
            a, b, _ = wall_face(name, hx, hy)
            seg = pymunk.Segment(body, a, b, 0.0)
            self.kind[seg] = ("wall", name)
            self.corners.append(a)
        for ob in self.cfg["obstacles"]:
            corners = box_corners(ob["centre"], ob["size"], ob["yaw"])
            self.kind[pymunk.Poly(body, corners)] = ("obstacle", ob["colour"])
            self.corners += corners
        feeder = pymunk.Circle(body, self.cfg["feeder"]["radius"], tuple(self.cfg["feeder"]["position"]))
        self.kind[feeder] = ("feeder", None)
        self.space.add(*self.kind)
        self.panels = landmark_panels(self.cfg)
        self.hx, self.hy = hx, hy

    def rays(self, poses, bearings):
        """Per robot and ray: (distance from the centre or inf, colour, sure) where `sure` is
        False for rays through a corner or along a panel's edge."""
        robots = []
        for i, (x, y, _) in enumerate(poses):
            disc = pymunk.Circle(self.space.static_body, self.world.robots[i].radius, (x, y))
            disc.filter = pymunk.ShapeFilter(group=i + 1)  # its own rays pass it
            self.kind[disc] = ("robot", self.world.robots[i].colour)
            robots.append(disc)
        self.space.add(*robots)
        out = []
        for i, (x, y, yaw) in enumerate(poses):
            row = []
            for b in bearings:
                end = (x + REACH * math.cos(yaw + b), y + REACH * math.sin(yaw + b))
                hit = self.space.segment_query_first((x, y), end, 0.0, pymunk.ShapeFilter(group=i + 1))
                row.append((math.inf, np.zeros(3), True) if hit is None else self._seen(hit))
            out.append(row)
        self.space.remove(*robots)
        for disc in robots:
            del self.kind[disc]
        return out

    def _seen(self, hit):
        kind, what = self.kind[hit.shape]
        point = tuple(hit.point)
        sure = min(math.dist(point, c) for c in self.corners) > EDGE
        shading = self.cfg["arena"]["shading"]
        if kind == "robot":
            colour = np.asarray(what, dtype=float)
        elif kind == "feeder":
            colour = np.asarray(self.cfg["feeder"]["colour_full" if self.world.feeder.full else "colour_empty"],
                                dtype=float)
        elif kind == "obstacle":
            colour = np.asarray(what, dtype=float) * shading[_light(*hit.normal)]
        else:
            colour = np.asarray(self.cfg["arena"]["wall_colour"], dtype=float)
            a, _, _ = wall_face(what, self.hx, self.hy)
            d = math.dist(a, point)
            for p in self.panels:
                if p.wall == what:
                    sure &= min(abs(d - p.d0), abs(d - p.d1)) > EDGE
                    if p.d0 <= d <= p.d1:
                        colour = np.asarray(self.cfg["landmarks"][p.landmark]["colour"], dtype=float)
            colour = colour * shading[what]
        return hit.alpha * REACH, colour, sure


def _free_pose(rng, world, reference, others, facing_wall):
    """A random pose whose body is clear of walls, obstacles, feeder and the other robots;
    `facing_wall`: 0-4 cm from the east wall, looking at it (the IR sensors see it)."""
    hx, hy = half_extents(world.wcfg["arena"])
    r = world.robots[0].radius
    while True:
        x, y, yaw = rng.uniform(-hx + r, hx - r), rng.uniform(-hy + r, hy - r), rng.uniform(-math.pi, math.pi)
        if facing_wall:
            x, yaw = hx - r - rng.uniform(0.002, 0.04), rng.uniform(-0.3, 0.3)
        clear = not reference.space.point_query((x, y), r + 1e-3, pymunk.ShapeFilter())
        if clear and all(math.hypot(x - ox, y - oy) > 2 * r + 1e-3 for ox, oy, _ in others):
            return float(x), float(y), float(yaw)


@pytest.fixture(scope="module")
def family(tmp_path_factory):
    out = tmp_path_factory.mktemp("worlds")
    return worldgen.write_family(seed=11, count=3, out=str(out))


@pytest.mark.parametrize("index", range(3))
def test_noisy_sense_matches_the_plain_reference_on_random_worlds(family, index):
    config = load_config(world_path=family[index])
    assert config.world_path != str(DEFAULT_WORLD)
    seed = 40 + index
    world = World(config, robots=2, seed=seed, noise_prefetch=False)
    ir, cam = world.ir, world.camera
    n_ir, n_px = len(ir.angles), cam.pixels
    # The sensor noise streams (world.reset): robot k draws its IR values then its pixels' rgb.
    streams = np.random.SeedSequence(seed).spawn(1 + 3 * len(config.world["robots"]))
    noise_rngs = [np.random.default_rng(streams[2 + 3 * k]) for k in range(2)]
    reference = Reference(world)
    bearings = np.concatenate((cam.bearings, ir.angles))
    rng = np.random.default_rng(index)
    sure_pixels = ir_hits = 0
    for trial in range(8):
        world.feeder.full = trial % 2 == 0
        poses = []
        for name in world.names:
            poses.append(_free_pose(rng, world, reference, poses, facing_wall=not poses and trial % 2 == 1))
            world.set_pose(name, *poses[-1])
        readings = world.sense()
        seen = reference.rays([world.robot(n).pose for n in world.names], bearings)
        for k, name in enumerate(world.names):
            noise = noise_rngs[k].standard_normal(n_ir + 3 * n_px)
            got = readings[name]
            t = np.array([d for d, _, _ in seen[k]])
            colour = np.array([c for _, c, _ in seen[k][:n_px]])
            sure = np.array([s for _, _, s in seen[k][:n_px]])
            pixels = np.clip(np.rint(colour + cam.noise_sd * noise[n_ir:].reshape(n_px, 3)), 0, 255)
            assert np.array_equal(got.image[0][sure], pixels[sure]), (index, trial, name)
            sure_pixels += np.count_nonzero(sure)
            distance = t[n_px:] - world.robots[k].radius
            assert got.ir_distance == pytest.approx(distance, abs=1e-9)
            value = ir.noisy_value(distance, noise[:n_ir])
            assert got.ir_value == pytest.approx(value, rel=1e-9, abs=1e-9)
            assert got.ir_range == pytest.approx(ir.distance(value), rel=1e-9, abs=1e-12)
            ir_hits += np.count_nonzero(got.ir_value > 0)
    assert sure_pixels > 0.95 * 8 * 2 * n_px
    assert ir_hits >= 4 * 2  # each pose facing a wall: its two middle sensors (+/-10 deg) see it
