"""Benchmark: what recording costs a lockstep run (issue 6: at most 20 % of the RTF).

``run()`` runs the synthetic lockstep loop (:mod:`recording.synthetic`: one or two robots,
every project topic of the simulator plus 5 schema activations and drive_in_control
per robot, a responder answering cmd_vel) in one process on one EventsExecutor, first
without and then with a :class:`recording.Recorder` (``all=True``, MCAP) in the same
executor, alternating ``repeats`` times, and reports the best real-time factor of each
(RTF = simulated seconds / wall seconds, 64 ms per tick).
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time


class _Consumers:
    """A node subscribing (deserializing, no-op) to every topic of the synthetic sim: what
    the schema graph does with sensors and activations in a real run."""

    def __init__(self, sim, index):
        from rclpy.node import Node

        from .recorder import message_class
        from .synthetic import LOCKSTEP_QOS
        self.node = Node(f"bench_consumers_{index}")
        for topic, msgtype in sim.topics.items():
            self.node.create_subscription(message_class(msgtype), topic, lambda m: None,
                                          LOCKSTEP_QOS)


def _one(ticks, robots, record, tmp, index, consumers=True, take="poll"):
    import rclpy
    from rclpy.experimental import EventsExecutor

    from .recorder import Recorder
    from .synthetic import Responder, SyntheticSim, run_lockstep

    ex = EventsExecutor()
    sim = SyntheticSim(ticks=ticks, robots=robots, name=f"bench_sim_{index}")
    resp = Responder(robots=robots, name=f"bench_responder_{index}")
    nodes = [sim, resp]
    if consumers:
        nodes.append(_Consumers(sim, index).node)
    rec = None
    if record:
        rec = Recorder(os.path.join(tmp, f"bag{index}"), all=True, take=take,
                       run_info={"bench": True}, node_name=f"bench_recorder_{index}")
        nodes.append(rec)
    for n in nodes:
        ex.add_node(n)
    try:
        cpu0 = time.process_time()
        wall, n_ticks = run_lockstep(ex, sim, resp, timeout=120.0,
                                     min_subscribers=int(record) + int(consumers))
        cpu = time.process_time() - cpu0
        if rec is not None:
            # every published message must be in the bag (reception is complete once
            # the last cmd_vel arrived: it was published after everything else)
            end = time.monotonic() + 2.0
            expected = dict(sim.published, **resp.published)
            while time.monotonic() < end and any(
                    rec.counts.get(t, 0) < c for t, c in expected.items()):
                ex.spin_once(timeout_sec=0.05)
            lost = {t: c - rec.counts.get(t, 0) for t, c in expected.items()
                    if rec.counts.get(t, 0) != c}
            if lost:
                print(f"recording.bench: bag counts differ from published: {lost}",
                      file=sys.stderr)
            rec.close()
        else:
            lost = {}
    finally:
        ex.shutdown()
        for n in nodes:
            n.destroy_node()
    return n_ticks * 0.064 / wall, n_ticks * 0.064 / cpu, lost


def _one_sim(ticks, robots, record, tmp, index, take="poll"):
    """The real simulator (khepera_sim) + a responder answering cmd_vel, +- a Recorder."""
    from rclpy.experimental import EventsExecutor
    from khepera_sim.node import KheperaSimNode

    from .recorder import Recorder
    from .synthetic import Responder

    ex = EventsExecutor()
    sim = KheperaSimNode(seed=index, rate="max", duration=ticks * 0.064, robots=len(robots),
                         node_name=f"bench_ksim_{index}",
                         robot_overrides={"energy": {"decay_per_tick": 0.0}})
    resp = Responder(robots=list(sim.world.names), name=f"bench_kresp_{index}")
    nodes = [sim, resp]
    if record:
        nodes.append(Recorder(os.path.join(tmp, f"kbag{index}"), all=True, take=take,
                              run_info={"bench": True}, node_name=f"bench_krec_{index}"))
    for n in nodes:
        ex.add_node(n)
    try:
        cpu0, t0, k0 = time.process_time(), time.perf_counter(), sim.world.tick
        while not sim.finished:
            ex.spin_once(timeout_sec=0.1)
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        n_ticks = sim.world.tick - k0
        lost = {}
        if record:
            nodes[-1].close()
            lost = dict(nodes[-1].gaps)
    finally:
        ex.shutdown()
        for n in nodes:
            n.destroy_node()
    return n_ticks * 0.064 / wall, n_ticks * 0.064 / cpu, lost


def _scenario(ticks, robots, repeats, tmp, consumers, take, base):
    without, with_, cwithout, cwith, lost = [], [], [], [], 0
    one = _one_sim if consumers == "sim" else _one
    for i in range(repeats):
        if one is _one_sim:
            rtf, crtf, _ = one(ticks, robots, False, tmp, base + 2 * i)
        else:
            rtf, crtf, _ = one(ticks, robots, False, tmp, base + 2 * i, consumers)
        without.append(rtf)
        cwithout.append(crtf)
        if one is _one_sim:
            rtf, crtf, lost_i = one(ticks, robots, True, tmp, base + 2 * i + 1, take)
        else:
            rtf, crtf, lost_i = one(ticks, robots, True, tmp, base + 2 * i + 1, consumers, take)
        with_.append(rtf)
        cwith.append(crtf)
        lost += sum(abs(v) for v in lost_i.values())
    x, y = max(without), max(with_)
    cx, cy = max(cwithout), max(cwith)
    return {"rtf_without": round(x, 2), "rtf_with": round(y, 2), "cost": round(1 - y / x, 3),
            "cpu_rtf_without": round(cx, 2), "cpu_rtf_with": round(cy, 2),
            "cpu_cost": round(1 - cy / cx, 3), "lost_messages": lost}


def run(ticks=1000, robots=("khepera1", "khepera2"), repeats=3, scenarios=None):
    """Recording cost of a lockstep loop (best of ``repeats`` alternating runs each).

    Returns ``{"rtf_without", "rtf_with", "cost"}`` (+ ``cpu_*``: the same from process
    CPU time, less sensitive to other load on the machine) for the first scenario, and
    every scenario under ``"scenarios"``:

    - ``khepera_sim_poll`` (when khepera_sim is importable; the main one): the real
      simulator, two robots, every sensor topic, with a responder answering cmd_vel; the
      recorder (``take="poll"``, all topics) in the same EventsExecutor.
    - ``consumers_poll`` / ``consumers_callback``: the synthetic loop (recording.synthetic)
      in which every topic already has a consumer, as in a real run where schema nodes
      subscribe to sensors and activations; poll vs callback take mode.
    - ``bare_poll``: the synthetic loop with the recorder as the only subscriber (its
      cost then includes all message delivery): the worst case.

    RTF = simulated s / wall s (64 ms ticks).
    """
    import rclpy
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    own_init = not rclpy.ok()
    if own_init:
        rclpy.init()
    tmp = tempfile.mkdtemp(prefix="recbench_")
    robots = list(robots)
    if scenarios is None:
        scenarios = {}
        try:
            import khepera_sim.node  # noqa: F401
            scenarios["khepera_sim_poll"] = ("sim", "poll")
        except ImportError:
            pass
        scenarios.update({"consumers_poll": (True, "poll"),
                          "consumers_callback": (True, "callback"),
                          "bare_poll": (False, "poll")})
    results = {}
    try:
        _one(100, robots, True, tmp, 0)                 # warm-up (imports, typestore)
        for n, (name, (consumers, take)) in enumerate(scenarios.items()):
            results[name] = _scenario(ticks, robots, repeats, tmp, consumers, take,
                                      100 * (n + 1))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if own_init:
            rclpy.try_shutdown()
    main = results[next(iter(results))]
    return dict(main, ticks=ticks, robots=len(robots), repeats=repeats, scenarios=results)


if __name__ == "__main__":
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    print(json.dumps(run(), indent=1))
