"""The simulated Khepera: a pymunk disc with differential drive and noisy wheels."""
from __future__ import annotations

import math

import numpy as np
import pymunk

from .noise import NoiseStream

# The public properties' own accessors, called directly: `body.velocity = v` first runs
# pymunk's typing mixin __setattr__, a Python frame that only forwards to the property
# (half the cost of a set). These run once or twice per robot and tick.
_SET_VELOCITY = pymunk.Body.velocity.fset
_SET_ANGULAR_VELOCITY = pymunk.Body.angular_velocity.fset
_GET_POSITION = pymunk.Body.position.fget
_GET_ANGLE = pymunk.Body.angle.fget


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
        self._wheel_noise = NoiseStream(rng, (2,), as_floats=True)
        mass = cfg["body"]["mass"]
        self.body = pymunk.Body(mass, pymunk.moment_for_circle(mass, 0, self.radius))
        self.body.position = (float(pose[0]), float(pose[1]))
        self.body.angle = float(pose[2])
        self.sync()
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
        self.injury_received = 0.0  # injury accrued during the last tick (what a robot can feel)
        self.feeding_ticks = []  # trial ticks of the feedings
        self.death_tick = None
        self.death_cause = None
        self.in_feeder_contact = False
        # self.pose: (x, y, yaw), yaw wrapped to [-pi, pi); self.angle: the body's angle
        # (not wrapped); both set by sync().

    @property
    def feedings(self) -> int:
        """How many times the robot fed in this trial."""
        return len(self.feeding_ticks)

    def sync(self):
        """Cache the pose from the physics body (after each step / teleport): pymunk
        property access is slow and the pose is read several times per tick."""
        body = self.body
        x, y = _GET_POSITION(body)
        angle = self.angle = _GET_ANGLE(body)
        self.pose = (x, y, (angle + math.pi) % (2.0 * math.pi) - math.pi)

    def drive(self, linear: float, angular: float, period: float):
        """Set this tick's wheel speeds from a (validated, finite) velocity command and the
        body velocity for the coming tick (once per tick, not per substep).

        Free motion: the exact unicycle arc of (v, w) over `period` ends where the chord
        does, so the body moves along the chord (direction heading + w*T/2, speed
        v*sinc(w*T/2)) and turns at w. Contacts then change the velocity inside the tick
        (friction 0: sliding along walls). Setting it once per tick keeps Python out of
        pymunk's inner loop and the contact solver in charge after a collision.
        """
        half = angular * self.base / 2.0
        top = self.max_speed
        # min(max(x, -top), top), spelled out (cheaper than the two builtins, the same floats).
        left = linear - half
        left = -top if -top > left else left
        left = top if top < left else left
        right = linear + half
        right = -top if -top > right else right
        right = top if top < right else right
        n_left, n_right = self._wheel_noise.next()
        left *= 1.0 + self.wheel_noise_sd * n_left
        right *= 1.0 + self.wheel_noise_sd * n_right
        self.wheels = (left, right)
        v = self.v = (left + right) / 2.0
        w = self.w = (right - left) / self.base
        half = 0.5 * w * period
        speed = v * (math.sin(half) / half if abs(half) > 1e-12 else 1.0)
        body = self.body
        a = self.angle + half               # the body's angle, as of the last sync()
        _SET_VELOCITY(body, (speed * math.cos(a), speed * math.sin(a)))
        _SET_ANGULAR_VELOCITY(body, w)
