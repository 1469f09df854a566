"""The simulated arena, built data-driven from config: physics, sensors and metabolism.

`World` is plain Python (no ROS): `reset(seed)`, then per tick `sense()` (sensor readings of
the current tick) and `step(commands)` (advance to the next tick). The ROS node only
dispatches between this class and topics.

Sensing runs in compiled kernels (`raycast`, numba), three calls per tick for all live
robots: the camera and IR rays with the noisy pixels and the IR exponent, the noisy IR
values, the IR ranges; numpy's exp and log run between them. Physics is pymunk, through its public API.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np
import pymunk

from .arena import half_extents, panels_by_wall
from .camera import CameraModel
from .config import SimConfig, load_config
from .ir import IRModel
from .metabolism import Feeder, Metabolism
from .noise import NoiseStreams
from .robot import Robot

# Wall name -> (start, end) of its inner face as multiples of the half size, and the
# direction its face looks. Shading keys are the walls' names in world.yaml.
_WALLS = {
    "north": ((-1, 1), (1, 1)),
    "east": ((1, 1), (1, -1)),
    "south": ((1, -1), (-1, -1)),
    "west": ((-1, -1), (-1, 1)),
}


def _shading_key(nx: float, ny: float) -> str:
    """Which wall's light a surface with outward normal n gets.

    The north wall's face looks south (normal -y), so a south-looking obstacle face is lit
    like the north wall, and so on (nearest of the four directions).
    """
    if abs(ny) >= abs(nx):
        return "north" if ny < 0 else "south"
    return "east" if nx < 0 else "west"


@dataclass(slots=True)
class Reading:
    """One robot's sensor readings and state at one tick."""

    ir_value: np.ndarray     # (6,) noisy raw IR values, 0..max_value
    ir_range: np.ndarray     # (6,) distance recovered from ir_value [m], inf = nothing in range
    ir_distance: np.ndarray  # (6,) true distance along each IR ray [m] (inf: nothing hit)
    image: np.ndarray        # (1, W, 3) uint8
    pose: tuple              # (x, y, yaw)
    energy: float
    injury: float
    injury_received: float   # injury accrued during the last tick
    strength: float
    charging: bool           # in feeder contact


class World:
    """The arena with walls, landmark panels, feeder, obstacles and 1-2 robots.

    `robots`: how many of world.yaml's robots take part (the first N), or a list of names.
    `noise_prefetch`: draw the next block of sensor noise on a background thread (the
    same draws; see noise.NoiseStreams).
    Time: `tick` is absolute (monotonic across resets), `trial_tick` counts from the reset.
    """

    def __init__(self, config: SimConfig | None = None, robots=1, seed: int = 0, start_tick: int = 0,
                 noise_prefetch: bool = True):
        self.config = config or load_config()
        self.wcfg, self.rcfg = self.config.world, self.config.robot
        specs = self.wcfg["robots"]
        if isinstance(robots, int):
            if not 1 <= robots <= len(specs):
                raise ValueError(f"robots must be 1..{len(specs)} (robots in {self.config.world_path}), got {robots}")
            self.specs = specs[:robots]
        else:
            by_name = {s["name"]: s for s in specs}
            unknown = [n for n in robots if n not in by_name]
            if unknown or not robots:
                raise ValueError(f"unknown robot(s) {unknown} (known: {list(by_name)})")
            self.specs = [by_name[n] for n in robots]
        self.names = [s["name"] for s in self.specs]
        self.noise_prefetch = noise_prefetch   # sensor noise drawn ahead on a second thread (noise.py)
        self.tick_period = self.rcfg["tick_period"]
        self.tick_ns = int(round(self.tick_period * 1e9))
        self.ir = IRModel(self.rcfg["ir"])
        self.camera = CameraModel(self.rcfg["camera"])
        self.metabolism = Metabolism(self.rcfg)
        self._build_segments()
        # Compiled sensing kernels, imported here rather than at module level: importing
        # numba costs ~0.5 s, which processes that only read the config should not pay.
        from . import raycast
        self._kernels = raycast
        self._ir_constants = np.array([getattr(self.ir, name) for name in raycast.IR_CONSTANTS])
        self.tick = start_tick - 1
        self.seed = None
        self.faults = None  # khepera_sim.faults.SensorFaults, if any are injected
        self.reset(seed, start_tick)

    # ------------------------------------------------------------ static scene

    def _build_segments(self):
        """Camera/IR geometry: the four wall faces and the obstacle box edges.

        Colour of a segment hit at parameter s (0..1 along it): `lo_colour` if s < lo,
        `hi_colour` if s > hi, else `colour`. Walls use these for the landmark panels
        (`_wall_pieces`); everything is pre-multiplied by its shading factor.
        """
        arena = self.wcfg["arena"]
        half = half_extents(arena)
        shading = arena["shading"]
        wall_colour = np.asarray(arena["wall_colour"], dtype=float)
        panels = panels_by_wall(self.wcfg)
        starts, ends, mid, lo_c, hi_c, lo, hi = [], [], [], [], [], [], []
        for name, (p0, p1) in _WALLS.items():
            a = np.array(p0, dtype=float) * half
            b = np.array(p1, dtype=float) * half
            for piece in self._wall_pieces(a, b, panels[name], wall_colour, shading[name]):
                for out, value in zip((starts, ends, mid, lo_c, hi_c, lo, hi), piece):
                    out.append(value)
        self._obstacle_polys = []
        for ob in self.wcfg["obstacles"]:
            corners = self._box_corners(ob["centre"], ob["size"], ob["yaw"])
            self._obstacle_polys.append(corners)
            for i in range(4):
                p, q = corners[i], corners[(i + 1) % 4]
                e = q - p
                normal = np.array([e[1], -e[0]]) / np.linalg.norm(e)  # corners are counter-clockwise
                col = np.asarray(ob["colour"], dtype=float) * shading[_shading_key(*normal)]
                starts.append(p)
                ends.append(q)
                mid.append(col)
                lo_c.append(col)
                hi_c.append(col)
                lo.append(0.0)
                hi.append(1.0)
        starts, ends = np.array(starts, dtype=float), np.array(ends, dtype=float)
        # Rows (ax, ay, ex, ey): segment a + s e, s in [0, 1] (raycast.cast).
        self.segments = np.ascontiguousarray(np.hstack((starts, ends - starts)))
        # Per segment: plain, below-lo and above-hi colour; and (lo, hi).
        self._seg_colours = np.ascontiguousarray(np.stack((mid, lo_c, hi_c), axis=1), dtype=float)
        self._seg_bounds = np.ascontiguousarray(np.stack((lo, hi), axis=1), dtype=float)
        self._feeder_geometry = None  # (x, y, r) of the feeder, set by reset()
        self._ray_bearings = np.ascontiguousarray(np.concatenate((self.camera.bearings, self.ir.angles)))

    def _wall_pieces(self, a, b, panels, wall_colour, shade):
        """Segments (start, end, plain, lo colour, hi colour, lo, hi) of one wall face a -> b.

        Panels only at the face's ends (corner panels: the default world) make one segment
        whose lo/hi parts are the panels. Otherwise the face is cut halfway between
        neighbouring panels, one segment per panel with the panel as its middle part.
        """
        length = float(np.linalg.norm(b - a))
        col = wall_colour * shade
        colour = [np.asarray(self.wcfg["landmarks"][p.landmark]["colour"], dtype=float) * shade for p in panels]
        n_start = sum(p.at_start for p in panels)
        n_end = sum(p.at_end and not p.at_start for p in panels)
        if n_start <= 1 and n_end <= 1 and n_start + n_end == len(panels):
            lo_t, hi_t, col_lo, col_hi = 0.0, 1.0, col, col
            for p, c in zip(panels, colour):
                if p.at_start:
                    lo_t, col_lo = min(p.extent / length, 1.0), c
                else:
                    hi_t, col_hi = max(1.0 - p.extent / length, 0.0), c
            return [(a, b, col, col_lo, col_hi, lo_t, hi_t)]
        cuts = [0.0] + [(p.d1 + q.d0) / 2.0 for p, q in zip(panels, panels[1:])] + [length]
        pieces = []
        for p, c, c0, c1 in zip(panels, colour, cuts, cuts[1:]):
            span = c1 - c0
            pieces.append((a + (b - a) * (c0 / length), a + (b - a) * (c1 / length), c, col, col,
                           (p.d0 - c0) / span, (p.d1 - c0) / span))
        return pieces

    def _circle_colours(self, live):
        """Colours of the circles raycast.cast tests, by feeder state (full: True/False): the
        feeder, then the live robots."""
        fcfg = self.wcfg["feeder"]
        robots = [r.colour for r in live]
        return {full: np.array([fcfg["colour_full" if full else "colour_empty"]] + robots, dtype=float)
                for full in (True, False)}

    def _faulty_noise(self, noise):
        """The tick's noise rows with the active noise faults applied (faults.scale_noise)."""
        n_ir = len(self.ir.angles)
        ir_noise, cam_noise = self.faults.scale_noise(self, noise[:, :n_ir],
                                                      noise[:, n_ir:].reshape(len(noise), self.camera.pixels, 3))
        return np.concatenate((ir_noise, cam_noise.reshape(len(noise), -1)), axis=1)

    def _ray_buffers(self, n):
        """(t, hit, s, IR work) arrays for n robots, reused every tick (nothing of them leaves sense())."""
        k = len(self._ray_bearings)
        return np.empty((n, k)), np.empty((n, k), dtype=np.int64), np.empty((n, k)), np.empty((n, len(self.ir.angles)))

    @staticmethod
    def _box_corners(centre, size, yaw):
        hx, hy = size[0] / 2.0, size[1] / 2.0
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s], [s, c]])
        return local @ rot.T + np.asarray(centre, dtype=float)

    def _build_space(self):
        """A fresh pymunk space per trial: bit-identical physics for equal seeds."""
        rc = self.rcfg
        space = pymunk.Space()
        space.iterations = rc["physics_iterations"]
        space.collision_slop = rc["collision_slop"]
        space.collision_bias = rc["collision_bias"]
        static = space.static_body
        arena = self.wcfg["arena"]
        (hx, hy), th = half_extents(arena), arena["wall_thickness"]
        walls = [
            [(-hx - th, hy), (hx + th, hy), (hx + th, hy + th), (-hx - th, hy + th)],
            [(-hx - th, -hy - th), (hx + th, -hy - th), (hx + th, -hy), (-hx - th, -hy)],
            [(hx, -hy - th), (hx + th, -hy - th), (hx + th, hy + th), (hx, hy + th)],
            [(-hx - th, -hy - th), (-hx, -hy - th), (-hx, hy + th), (-hx - th, hy + th)],
        ]
        shapes = [pymunk.Poly(static, w) for w in walls]
        shapes += [pymunk.Poly(static, [tuple(p) for p in poly]) for poly in self._obstacle_polys]
        f = self.wcfg["feeder"]
        shapes.append(pymunk.Circle(static, f["radius"], tuple(f["position"])))
        for s in shapes:
            s.friction = 0.0
            s.elasticity = 0.0
        space.add(*shapes)
        return space

    # ------------------------------------------------------------ trials

    def reset(self, seed: int = 0, start_tick: int | None = None):
        """Start a new trial with `seed` at absolute tick `start_tick` (default: last tick + 1)."""
        self.seed = int(seed)
        self.start_tick = self.tick + 1 if start_tick is None else int(start_tick)
        self.tick = self.start_tick
        self.trial_tick = 0
        all_specs = self.wcfg["robots"]
        # Fixed stream layout per config robot: a robot's noise does not depend on how many
        # robots take part or on which sensors are read.
        streams = np.random.SeedSequence(self.seed).spawn(1 + 3 * len(all_specs))
        start_rng = np.random.default_rng(streams[0])
        starts = {}
        for spec in all_specs:
            j, jy = spec["jitter_xy"], spec["jitter_yaw"]
            dx, dy, dyaw = start_rng.uniform(-1.0, 1.0, 3)
            starts[spec["name"]] = (spec["pose"][0] + j * dx, spec["pose"][1] + j * dy, spec["pose"][2] + jy * dyaw)
        self.space = self._build_space()
        self.robots = []
        self._slot = {spec["name"]: i for i, spec in enumerate(self.specs)}
        sensor_rngs = []
        for spec in self.specs:
            k = [s["name"] for s in all_specs].index(spec["name"])
            robot = Robot(spec, self.rcfg, starts[spec["name"]], np.random.default_rng(streams[1 + 3 * k]))
            self.metabolism.start(robot)
            self.space.add(robot.body, robot.shape)
            self.robots.append(robot)
            sensor_rngs.append(np.random.default_rng(streams[2 + 3 * k]))
        # Per robot: its IR draws, then its pixel draws (3 per pixel), from its own stream.
        self._noise = NoiseStreams(sensor_rngs, (len(self.ir.angles) + 3 * self.camera.pixels,),
                                   prefetch=self.noise_prefetch)
        self.feeder = Feeder(self.wcfg["feeder"], self.tick_period)
        self._feeder_geometry = np.array([*self.feeder.position, self.feeder.radius], dtype=float)
        for r in self.robots:
            r.in_feeder_contact = self.feeder.touches(r)
        self._set_live()
        self._trace = []
        self._record_poses()
        self._readings = None
        return self.trial_info()

    def trial_info(self) -> dict:
        """The trial's identity (the ROS node adds the trial number)."""
        return {"seed": self.seed, "start_tick": self.start_tick, "robots": list(self.names)}

    def _record_poses(self):
        # Floats now, bytes on demand (trajectory_sha256): cheaper than hashing every tick.
        trace = self._trace
        for r in self.robots:
            if r.alive:
                trace.extend(r.pose)

    def robot(self, name: str) -> Robot:
        """The Robot called `name` (taking part in this run)."""
        return self.robots[self.names.index(name)]

    def set_pose(self, name: str, x: float, y: float, yaw: float):
        """Move a robot (tests, scripted scenarios); takes effect from the current tick's sensing."""
        robot = self.robot(name)
        robot.body.position = (float(x), float(y))
        robot.body.angle = float(yaw)
        robot.body.velocity = (0.0, 0.0)
        robot.body.angular_velocity = 0.0
        self.space.reindex_shapes_for_body(robot.body)
        robot.sync()
        robot.in_feeder_contact = self.feeder.touches(robot)
        self._readings = None

    # ------------------------------------------------------------ per tick

    @property
    def time(self) -> float:
        """Seconds since the trial start."""
        return self.trial_tick * self.tick_period

    @property
    def stamp_ns(self) -> int:
        """Simulated time of the current tick [ns]: tick * tick_period exactly."""
        return self.tick * self.tick_ns

    def live_robots(self):
        """Robots still in the world, in world order."""
        return list(self._live)

    def _set_live(self):
        # Kept, not recomputed per call: sense() and step() run at >= 1000 ticks/s.
        self._live = [r for r in self.robots if r.alive]
        self._live_circle_colours = self._circle_colours(self._live)
        self._live_buffers = self._ray_buffers(len(self._live))
        self._live_slots = [self._slot[r.name] for r in self._live]

    def sense(self) -> dict:
        """Sensor readings of the current tick for every live robot: {name: Reading}.

        Computed once per tick (cached): noise is drawn exactly once per tick. Poses are
        those of the last step() or set_pose(); move bodies only through set_pose().
        """
        if self._readings is not None:
            return self._readings
        live = self._live
        out = {}
        if live:
            k, ir, cam = self._kernels, self.ir, self.camera
            n = len(live)
            poses = [r.pose for r in live]
            t, hit, s_hit, work = self._live_buffers
            # Fresh per tick: readings may be kept by their users.
            ir_out = np.empty((3, n, len(ir.angles)))   # true distance, noisy value, range
            images = np.empty((n, 1, cam.pixels, 3), dtype=np.uint8)
            # One stream per robot: its IR draws, then its pixel draws.
            noise = self._noise.next(self._live_slots)
            if self.faults is not None:  # injected sensor faults (khepera_sim.faults)
                noise = self._faulty_noise(noise)
            # One batch: per robot, the camera rays then the IR rays, all from its centre
            # (the IR sensors sit on the rim).
            k.sense_rays(np.array(poses), self._ray_bearings, self.segments, self._feeder_geometry, live[0].radius,
                         self._seg_colours, self._seg_bounds, self._live_circle_colours[self.feeder.full], noise,
                         cam.noise_sd, self._ir_constants, t, hit, s_hit, images, ir_out, work)
            np.exp(work, out=work)  # numpy's exp and log, not the compiled ones (see raycast)
            k.sense_ir_values(ir_out, work, noise, self._ir_constants)
            np.log(work, out=work)
            k.sense_ir_ranges(ir_out, work, self._ir_constants)
            ir_dist, ir_value, ir_range = ir_out
            for r, value, rng, dist, image, pose in zip(live, ir_value, ir_range, ir_dist, images, poses):
                out[r.name] = Reading(value, rng, dist, image, pose, r.energy, r.injury, r.injury_received,
                                      r.strength, r.in_feeder_contact)
        if self.faults is not None and out:
            out = self.faults.apply(self, out)
        self._readings = out
        return out

    def step(self, commands: dict | None = None) -> list:
        """Advance one tick with {name: (linear m/s, angular rad/s)} (missing -> zero).

        Returns the tick's events (feeding, death) as dicts with "tick" and "time" added.
        Commands must be finite: the node filters bad ones before calling this.
        """
        commands = commands or {}
        live = self._live
        period = self.tick_period
        for r in live:
            v, w = commands.get(r.name, (0.0, 0.0))
            r.drive(float(v), float(w), period)
        substeps = self.rcfg["physics_substeps"]
        dt = period / substeps
        step = self.space.step
        for _ in range(substeps):
            step(dt)
        for r in live:
            r.sync()
        self.tick += 1
        self.trial_tick += 1
        self._readings = None
        events = self.metabolism.update(self.robots, self.feeder, self.trial_tick)
        for ev in events:
            if ev["type"] == "death":
                robot = self.robots[self.names.index(ev["robot"])]
                self.space.remove(robot.body, robot.shape)  # dead robots leave the arena
                self._set_live()
            ev["tick"] = self.tick
            ev["time"] = self.time
        self._record_poses()
        return events

    # ------------------------------------------------------------ results

    def trajectory_sha256(self) -> str:
        """sha256 over the current trial's pose trace: per tick, per live robot, x,y,yaw as <f8."""
        return hashlib.sha256(np.asarray(self._trace, dtype="<f8").tobytes()).hexdigest()

    def stats(self) -> dict:
        """Per-robot results of the current trial."""
        return {
            "trial_time": self.time,
            "tick": self.tick,
            "start_tick": self.start_tick,
            "seed": self.seed,
            "feedings": {r.name: r.feedings for r in self.robots},
            "feeding_times": {r.name: [round(t * self.tick_period, 3) for t in r.feeding_ticks] for r in self.robots},
            "alive": {r.name: r.alive for r in self.robots},
            "death_time": {r.name: (None if r.death_tick is None else r.death_tick * self.tick_period)
                           for r in self.robots},
            "death_cause": {r.name: r.death_cause for r in self.robots},
            "energy": {r.name: r.energy for r in self.robots},
            "injury": {r.name: r.injury for r in self.robots},
            "feeder_full": self.feeder.full,
        }
