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
import tempfile
import time


def _one(ticks, robots, record, tmp, index):
    import rclpy
    from rclpy.experimental import EventsExecutor

    from .recorder import Recorder
    from .synthetic import Responder, SyntheticSim, run_lockstep

    ex = EventsExecutor()
    sim = SyntheticSim(ticks=ticks, robots=robots, name=f"bench_sim_{index}")
    resp = Responder(robots=robots, name=f"bench_responder_{index}")
    nodes = [sim, resp]
    rec = None
    if record:
        rec = Recorder(os.path.join(tmp, f"bag{index}"), all=True,
                       run_info={"bench": True}, node_name=f"bench_recorder_{index}")
        nodes.append(rec)
    for n in nodes:
        ex.add_node(n)
    try:
        wall, n_ticks = run_lockstep(ex, sim, resp, timeout=120.0,
                                     min_subscribers=1 if record else 0)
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
            rec.close()
        else:
            lost = {}
    finally:
        ex.shutdown()
        for n in nodes:
            n.destroy_node()
    return n_ticks * 0.064 / wall, lost


def run(ticks=1500, robots=("khepera1", "khepera2"), repeats=3):
    """{"rtf_without", "rtf_with", "cost": 1 - with/without, "ticks", "robots", "lost"}."""
    import rclpy
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    own_init = not rclpy.ok()
    if own_init:
        rclpy.init()
    tmp = tempfile.mkdtemp(prefix="recbench_")
    without, with_, lost = [], [], {}
    try:
        _one(100, list(robots), True, tmp, 0)            # warm-up (imports, typestore)
        for i in range(repeats):
            without.append(_one(ticks, list(robots), False, tmp, 2 * i + 1)[0])
            rtf, lost_i = _one(ticks, list(robots), True, tmp, 2 * i + 2)
            with_.append(rtf)
            for t, c in lost_i.items():
                lost[t] = lost.get(t, 0) + c
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if own_init:
            rclpy.try_shutdown()
    x, y = max(without), max(with_)
    return {"rtf_without": round(x, 2), "rtf_with": round(y, 2), "cost": round(1 - y / x, 3),
            "ticks": ticks, "robots": len(robots), "repeats": repeats,
            "lost_messages": sum(lost.values())}


if __name__ == "__main__":
    os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    print(json.dumps(run()))
