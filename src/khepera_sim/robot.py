"""The simulated Khepera: a pymunk disc with differential drive and noisy wheels."""
from __future__ import annotations

import math

import numpy as np
import pymunk

from .noise import NoiseStream


class Robot:
    """One Khepera: body, wheel model and the per-robot state the simulator tracks.

    Wheel model: (linear v, angular w) -> wheel surface speeds v -/+ w*base/2, each clipped
    to +/- max_speed, then multiplied by (1 + N(0, noise_sd)) once per tick (seeded).
    """

    def __init__(self, spec: dict, cfg: dict, pose, rng: np.random.Generator):
        self.name = spec["name"]
        self.strength = spec["strength"]
        self.colour = np.asarray(spec["colour"], dtype=float)
        self.radius = cfg["body"]["diameter"] / 2.0
        self.base = cfg["wheels"]["base"]
        self.max_speed = cfg["wheels"]["max_speed"]
        self.wheel_noise_sd = cfg["wheels"]["noise_sd"]
        self._wheel_noise = NoiseStream(rng, (2,))
        mass = cfg["body"]["mass"]
        self.body = pymunk.Body(mass, pymunk.moment_for_circle(mass, 0, self.radius))
        self.body.position = (float(pose[0]), float(pose[1]))
        self.body.angle = float(pose[2])
        self.sync()
        self.body.velocity_func = self._velocity_func
        self.shape = pymunk.Circle(self.body, self.radius)
        self.shape.friction = 0.0
        self.shape.elasticity = 0.0
        # Commanded body velocities for the current tick (after clipping and noise).
        self.v = 0.0
        self.w = 0.0
        self.wheels = (0.0, 0.0)
        self.alive = True
        self.energy = 0.0
        self.injury = 0.0
        self.feedings = 0
        self.death_tick = None
        self.death_cause = None
        self.in_feeder_contact = False
        # self.pose: (x, y, yaw), yaw wrapped to [-pi, pi); set by sync().

    def sync(self):
        """Cache the pose from the physics body (after each step / teleport): pymunk
        property access is slow and the pose is read several times per tick."""
        x, y = self.body.position
        yaw = (self.body.angle + math.pi) % (2.0 * math.pi) - math.pi
        self.pose = (float(x), float(y), float(yaw))

    def command(self, linear: float, angular: float):
        """Set this tick's wheel speeds from a (validated, finite) velocity command."""
        half = angular * self.base / 2.0
        left = min(max(linear - half, -self.max_speed), self.max_speed)
        right = min(max(linear + half, -self.max_speed), self.max_speed)
        noise = self._wheel_noise.next()
        left *= 1.0 + self.wheel_noise_sd * float(noise[0])
        right *= 1.0 + self.wheel_noise_sd * float(noise[1])
        self.wheels = (left, right)
        self.v = (left + right) / 2.0
        self.w = (right - left) / self.base

    def _velocity_func(self, body, gravity, damping, dt):
        """pymunk velocity update: impose the commanded velocity along the heading (no slip).

        Chipmunk integrates positions first and velocities (this callback) second, then
        runs the contact solver; setting the velocity here lets the solver cancel motion
        into a wall before it is integrated. Setting it before space.step() instead lets
        the robot sink ~2 cm into walls.
        """
        a = body.angle
        body.velocity = (self.v * math.cos(a), self.v * math.sin(a))
        body.angular_velocity = self.w
