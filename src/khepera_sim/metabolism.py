"""Energy, feeder and injury rules (paper 5.3 and 6.1), independent of physics and ROS."""
from __future__ import annotations

import math


class Feeder:
    """The feeder cylinder: full until touched, then empty for refill_time seconds."""

    def __init__(self, cfg: dict, tick_period: float):
        self.position = tuple(cfg["position"])
        self.radius = cfg["radius"]
        self.contact_distance = cfg["contact_distance"]
        # Refill after this many ticks (the first tick whose elapsed time >= refill_time).
        self.refill_ticks = math.ceil(cfg["refill_time"] / tick_period - 1e-9)
        self.full = True
        self.emptied_at = None  # trial tick

    def touches(self, robot) -> bool:
        """Body gap to the feeder <= contact_distance."""
        x, y = robot.pose[0], robot.pose[1]
        gap = math.hypot(x - self.position[0], y - self.position[1]) - robot.radius - self.radius
        return gap <= self.contact_distance

    def update(self, trial_tick: int):
        """Refill when the refill time has passed."""
        if not self.full and trial_tick - self.emptied_at >= self.refill_ticks:
            self.full = True
            self.emptied_at = None


class Metabolism:
    """Per-tick energy decay, feeding and conflict injury; returns event dicts."""

    def __init__(self, cfg: dict):
        self.initial = cfg["energy"]["initial"]
        self.max = cfg["energy"]["max"]
        self.decay = cfg["energy"]["decay_per_tick"]
        self.proximity = cfg["injury"]["proximity"]
        self.rate = cfg["injury"]["rate"]
        self.threshold = cfg["injury"]["threshold"]

    def start(self, robot):
        """Trial start state of a robot."""
        robot.energy = self.initial
        robot.injury = 0.0
        robot.injury_received = 0.0

    def update(self, robots, feeder: Feeder, trial_tick: int):
        """Apply one tick to the live robots (list in world order); return events (no tick/time)."""
        events = []
        feeder.update(trial_tick)
        live = [r for r in robots if r.alive]
        for r in live:
            r.energy -= self.decay
            r.in_feeder_contact = feeder.touches(r)
            if r.in_feeder_contact and feeder.full:
                r.energy = self.max
                r.feeding_ticks.append(trial_tick)
                feeder.full = False
                feeder.emptied_at = trial_tick
                events.append({"type": "feeding", "robot": r.name, "feedings": r.feedings})
        # Injury from the state after this tick's motion, both robots at once.
        for r in live:
            r.injury_received = 0.0
        if len(live) == 2:
            a, b = live
            dist = math.hypot(a.pose[0] - b.pose[0], a.pose[1] - b.pose[1])
            if dist <= self.proximity:
                a.injury_received, b.injury_received = self.rate * b.strength, self.rate * a.strength
                a.injury, b.injury = a.injury + a.injury_received, b.injury + b.injury_received
        for r in live:
            # Tolerance: 1.0 - 625 * 0.0016 is ~1e-16, not exactly 0, and must count as empty.
            if r.energy <= 1e-9:
                r.energy = 0.0
                cause = "energy"
            elif r.injury > self.threshold:
                cause = "injury"
            else:
                continue
            r.alive = False
            r.death_tick = trial_tick
            r.death_cause = cause
            events.append({"type": "death", "robot": r.name, "cause": cause,
                           "energy": r.energy, "injury": r.injury})
        return events
