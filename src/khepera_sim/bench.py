"""Benchmark of the simulator (used by scripts/bench.py sim).

`run()` measures (1) the World alone: two robots, every sensor (camera + IR) read every
tick, no ROS, no controller (``rtf``: as the simulator runs, sensor noise drawn ahead on
a second thread; ``rtf_one_thread``: every draw on the simulating thread; ``cpu_rtf``:
against the process's CPU time, both threads); (2) the ROS node at rate max with an
in-process responder that answers every tick with a zero command (EventsExecutor, one
process); (3) ``plain``: the same World with its sensing done the plain way, one pymunk
segment query per ray on the physics space and the pixel colours and IR curve in Python
and numpy (:class:`PlainWorld`), in rounds alternating with (1) so both see the same
load: ``rtf_runs`` and ``plain_rtf_runs`` are the rounds' figures, ``rtf_median`` the
median of the World's, ``over_plain`` the median of the rounds' ratios (``cpu_``: the same
against CPU time; ``targets``: issue 16's two, on the wall-time figures).
Real-time factor = simulated seconds / wall seconds of one run.
"""
from __future__ import annotations

import os
import statistics
import time

from .config import load_config

# Keep both robots alive and driving for the whole run (the bench measures all sensors).
_OVERRIDES = {"energy": {"decay_per_tick": 0.0}, "injury": {"rate": 0.0}}


def _plain_world_class():
    import math

    import numpy as np
    import pymunk

    from .world import Reading, World, _shading_key

    class PlainWorld(World):
        """The World with the plain sensing: one pymunk segment query per ray (camera and
        IR rays from the robot's centre, its own disc left out), colours looked up per hit."""

        def _colour(self, info):
            """Colour of a hit, from world.yaml: robots and feeder by shape, walls and
            obstacles shaded by the face's normal, landmark panels near the corners."""
            shape = info.shape
            colour = self._shape_colour.get(shape)
            if colour is not None:
                return colour
            if shape is self._feeder_shape:
                return self._feeder_colour[self.feeder.full]
            nx, ny = info.normal
            shade = self._shading[_shading_key(nx, ny)]
            base = self._obstacle_colours.get(shape)
            if base is None:                     # a wall: a landmark panel near its corners?
                px, py = info.point
                base = self._wall_colour
                for (cx, cy), extent, lm_colour in self._landmarks:
                    dx, dy = abs(cx - px), abs(cy - py)
                    if min(dx, dy) < 1e-9 and max(dx, dy) <= extent:
                        base = lm_colour
            return [c * shade for c in base]

        def reset(self, seed=0, start_tick=None):
            info = super().reset(seed, start_tick)
            w = self.wcfg
            statics = [s for s in self.space.shapes if s.body is self.space.static_body]
            self._feeder_shape = next(s for s in statics if isinstance(s, pymunk.Circle))
            self._feeder_colour = {True: w["feeder"]["colour_full"], False: w["feeder"]["colour_empty"]}
            polys = [s for s in statics if isinstance(s, pymunk.Poly)][4:]   # after the 4 walls
            self._obstacle_colours = {s: ob["colour"] for s, ob in zip(polys, w["obstacles"])}
            self._shading = w["arena"]["shading"]
            self._wall_colour = w["arena"]["wall_colour"]
            self._landmarks = [(tuple(lm["corner"]), lm["extent"], lm["colour"]) for lm in w["landmarks"]]
            self._shape_colour = {r.shape: list(r.colour) for r in self.robots}
            for i, r in enumerate(self.robots):
                r.shape.filter = pymunk.ShapeFilter(group=i + 1)     # its own rays pass its disc
            return info

        def sense(self):
            if self._readings is not None:
                return self._readings
            live, ir, cam = self._live, self.ir, self.camera
            n_px, n_ir = cam.pixels, len(ir.angles)
            reach = 2.0 * self.wcfg["arena"]["size"]
            noise = self._noise.next(self._live_slots)
            query = self.space.segment_query_first
            black = [0.0, 0.0, 0.0]
            out = {}
            for j, r in enumerate(live):
                x, y, yaw = r.pose
                own = r.shape.filter
                hits = [query((x, y), (x + reach * math.cos(yaw + b), y + reach * math.sin(yaw + b)), 0.0, own)
                        for b in self._ray_bearings]
                colours = [black if h is None else self._colour(h) for h in hits[:n_px]]
                pixels = np.asarray(colours) + cam.noise_sd * noise[j, n_ir:].reshape(n_px, 3)
                image = np.clip(np.rint(pixels), 0, 255).astype(np.uint8)[None]
                dist = np.array([np.inf if h is None else h.alpha * reach - r.radius for h in hits[n_px:]])
                value = ir.noisy_value(dist, noise[j, :n_ir])
                out[r.name] = Reading(value, ir.distance(value), dist, image, r.pose, r.energy, r.injury,
                                      r.injury_received, r.strength, r.in_feeder_contact)
            self._readings = out
            return out

    return PlainWorld


def bench_world(ticks: int = 3000, seed: int = 1, noise_prefetch: bool = True, plain: bool = False) -> dict:
    """World alone: sense() + step() per tick (``plain``: the PlainWorld)."""
    from .world import World

    cls = _plain_world_class() if plain else World
    world = cls(load_config(robot_overrides=_OVERRIDES), robots=2, seed=seed, noise_prefetch=noise_prefetch)
    cmds = {world.names[0]: (0.1, 0.5), world.names[1]: (0.12, -0.4)}
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(ticks):
        world.sense()
        world.step(cmds)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    sim = ticks * world.tick_period
    # cpu_rtf: the same run against this process's CPU time (less sensitive to other load
    # on the machine); load_avg_1min says how contended the machine was.
    return {"rtf": sim / wall, "ms_per_tick": 1e3 * wall / ticks, "cpu_rtf": sim / cpu,
            "ticks": ticks, "robots": 2, "load_avg_1min": os.getloadavg()[0]}


def bench_node(ticks: int = 600) -> dict:
    """ROS node at rate max + in-process zero-command responder (answers on /clock)."""
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.experimental import EventsExecutor
    from rosgraph_msgs.msg import Clock

    from .node import KheperaSimNode
    from .qos import LOCKSTEP_QOS

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        duration = ticks * load_config().robot["tick_period"]
        # The streams are volatile: tick 0 waits until the responder's /clock reader has matched.
        sim = KheperaSimNode(rate="max", duration=duration, robots=2, robot_overrides=_OVERRIDES, context=context,
                             expected_readers={"/clock": 1})
        responder = rclpy.create_node("bench_responder", context=context)
        pubs = [responder.create_publisher(TwistStamped, f"/{n}/cmd_vel", LOCKSTEP_QOS) for n in sim.world.names]
        matched = time.monotonic() + 30        # and its commands are heard once their readers matched
        while min(p.get_subscription_count() for p in pubs) < 1 and time.monotonic() < matched:
            time.sleep(0.05)

        def answer(msg):
            cmd = TwistStamped()
            cmd.header.stamp = msg.clock
            for p in pubs:
                p.publish(cmd)

        responder.create_subscription(Clock, "/clock", answer, LOCKSTEP_QOS)
        executor = EventsExecutor(context=context)
        executor.add_node(sim)
        executor.add_node(responder)
        t0 = time.perf_counter()
        while not sim.finished and time.perf_counter() - t0 < 120:
            executor.spin_once(timeout_sec=0.1)
        wall = time.perf_counter() - t0
        done = sim.world.trial_tick
        executor.shutdown()
        sim.destroy_node()
        responder.destroy_node()
        return {"node_rtf": done * sim.world.tick_period / wall, "node_ms_per_tick": 1e3 * wall / max(done, 1),
                "node_ticks": done, "node_timeouts": sim.timeouts}
    finally:
        rclpy.shutdown(context=context)


def bench_plain(rounds: int = 5, ticks: int = 3000, plain_ticks: int = 250) -> dict:
    """``rounds`` rounds of the World then the PlainWorld, one after the other.

    ``*_cpu_*``: the same runs against the process's CPU time (both threads), which other
    load on the machine changes less than the wall time; ``load_avg_1min``: at the first and
    the last round; ``targets``: issue 16's (median >= 1000x real time, >= 10x the plain loop).
    """
    fast, plain = [], []
    bench_world(ticks=200)                     # warm-up: compiled kernels loaded
    for _ in range(rounds):
        fast.append(bench_world(ticks=ticks))
        plain.append(bench_world(ticks=plain_ticks, plain=True))
    rtf, plain_rtf = [f["rtf"] for f in fast], [p["rtf"] for p in plain]
    cpu, plain_cpu = [f["cpu_rtf"] for f in fast], [p["cpu_rtf"] for p in plain]
    ratios = sorted(f / p for f, p in zip(rtf, plain_rtf))
    cpu_ratios = sorted(f / p for f, p in zip(cpu, plain_cpu))
    result = {"rtf_median": round(statistics.median(rtf), 1), "rtf_runs": [round(f, 1) for f in rtf],
              "plain_rtf_median": round(statistics.median(plain_rtf), 1),
              "plain_rtf_runs": [round(p, 1) for p in plain_rtf],
              "over_plain": round(ratios[len(ratios) // 2], 2), "over_plain_runs": [round(r, 2) for r in ratios],
              "cpu_rtf_median": round(statistics.median(cpu), 1),
              "plain_cpu_rtf_median": round(statistics.median(plain_cpu), 1),
              "over_plain_cpu": round(cpu_ratios[len(cpu_ratios) // 2], 2),
              "load_avg_1min_rounds": [round(fast[0]["load_avg_1min"], 1), round(plain[-1]["load_avg_1min"], 1)]}
    result["targets"] = {"rtf_median>=1000": result["rtf_median"] >= 1000, "over_plain>=10": result["over_plain"] >= 10}
    return result


def run() -> dict:
    """The benchmarks merged into one dict (world keys first)."""
    result = bench_world()
    # The same run with every noise draw on the simulating thread: the one-core figure.
    one = bench_world(noise_prefetch=False)
    result.update(rtf_one_thread=one["rtf"], ms_per_tick_one_thread=one["ms_per_tick"])
    result.update(bench_plain())
    try:
        result.update(bench_node())
    except Exception as exc:  # the world number is the required one; report, don't hide
        result["node_error"] = repr(exc)
    return result
