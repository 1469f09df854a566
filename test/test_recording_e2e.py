"""End to end: record the real simulator (khepera_sim) in one EventsExecutor with a trivial
responder answering every tick's cmd_vel, then analyse the bag."""
import json
import time

import pytest

rclpy = pytest.importorskip("rclpy")
node_mod = pytest.importorskip("khepera_sim.node")
from rclpy.experimental import EventsExecutor  # noqa: E402

from recording.analysis import analyze  # noqa: E402
from recording.recorder import Recorder, run_info  # noqa: E402
from recording.synthetic import Responder  # noqa: E402


@pytest.mark.timeout(90)
def test_record_real_simulator_and_analyze(tmp_path):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    ex = EventsExecutor(context=ctx)
    nodes = []
    try:
        # The streams are volatile: tick 0 waits until a reader (the responder) has matched /clock.
        sim = node_mod.KheperaSimNode(seed=4, rate="max", duration=8.0, robots=2, context=ctx,
                                      expected_readers={"/clock": 1})
        nodes.append(sim)
        robots = list(sim.world.names)
        resp = Responder(robots=robots, name="e2e_responder", context=ctx)
        nodes.append(resp)
        bag = tmp_path / "bag"
        rec = Recorder(bag, all=True, context=ctx, node_name="e2e_recorder",
                       run_info=run_info(seed=4, tree=None, strategy="responder",
                                         hosting="one_process"))
        nodes.append(rec)
        # Volatile streams: the responder's commands are heard once the simulator's cmd_vel
        # readers have matched its writers (discovery runs without spinning).
        wait = time.monotonic() + 20
        while min(p.get_subscription_count() for p in resp._pubs.values()) < 1 and time.monotonic() < wait:
            time.sleep(0.05)
        for n in nodes:
            ex.add_node(n)
        deadline = time.monotonic() + 60
        while not sim.finished:
            assert time.monotonic() < deadline, "simulated trial did not finish"
            ex.spin_once(timeout_sec=0.1)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)
        stats = sim.stats()
        rec.close()
        counts = dict(rec.counts)
    finally:
        ex.shutdown()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)

    ticks = counts["/clock"]
    assert ticks >= int(8.0 / 0.064) - 1
    for robot in robots:
        for topic in ("pose", "energy", "injury", "camera/image_raw", "ir_0", "ir_5"):
            # a robot that died stops publishing: at most one message per tick
            assert 0 < counts[f"/{robot}/{topic}"] <= ticks
        assert counts[f"/{robot}/cmd_vel"] == resp.published[f"/{robot}/cmd_vel"]
    assert counts["/sim/trial"] >= 1 and counts["/sim/events"] >= 2

    metrics = analyze(bag, tmp_path / "out")
    (trial,) = metrics["trials"]
    assert trial["seed"] == 4
    feedings = stats["feedings"]
    if isinstance(feedings, dict):
        assert trial["feedings_total"] == {r: feedings.get(r, 0) for r in trial["robots"]}
    assert trial["weak_robot"] in robots
    assert (tmp_path / "out" / "trajectory.png").stat().st_size > 5000
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["trials"]
