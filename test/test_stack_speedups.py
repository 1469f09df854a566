"""The caches and shortcuts that make the stack fast must not change what anyone sees.

- freeze_json: frozen and checked in one walk; it may only say "JSON-able" when json.dumps
  agrees, and its length bound must hold.
- Percepts frozen once and shared; the camera image converted once per frozen percept.
- Vision/localisation fast paths: bit-identical to the straightforward numpy code.
- Subscription counts kept by matched events: a subscriber that appears later still gets
  the messages published after it matched.
- Sensor inputs handed over in-process by the simulator: the same trial as over DDS, the
  topics still published; no in-process source -> DDS subscriptions as before. So are the
  clock (the nodes' clocks set in-process, no /clock subscription of their own,
  use_sim_time still true) and the actuator's cmd_vel (handed to the simulator, still
  written, signed, for a DDS subscriber).
"""
from __future__ import annotations

import json
import math
from types import MappingProxyType

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schema_nodes import codec
from schema_nodes.schema import Context, Memory, NotSure, freeze, freeze_json, thaw
from schema_nodes.settle import SchemaCore
from schema_nodes.tick import Evaluate
from paper_trees import localization

# ----------------------------------------------------------------------------- freeze
from paper_trees import shared
from paper_trees import vision

_leaf = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text())
_key = st.one_of(st.text(), st.integers(), st.floats(), st.booleans(), st.none())
_data = st.recursive(_leaf, lambda c: st.one_of(st.lists(c), st.dictionaries(_key, c), st.tuples(c, c),
                                                st.lists(st.tuples(st.integers(), st.integers()))),
                     max_leaves=40)


@settings(max_examples=600, deadline=None)
@given(_data)
def test_freeze_json_agrees_with_json_dumps(value):
    try:
        text = json.dumps(value, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError):
        text = None
    try:
        frozen, bound = freeze_json(value)
    except NotSure:
        return
    assert text is not None, "freeze_json accepted what json.dumps refuses"
    assert len(text) <= bound
    assert frozen == freeze(value)
    assert json.dumps(thaw(frozen), separators=(",", ":")) == text


_SCRIPT: list = []


class _ScriptedMemory(Memory):
    """Returns _SCRIPT[tick] as its new state."""

    def evaluate(self, ctx, state):
        return _SCRIPT[ctx.tick]


def _old_memory_answers(values, name):
    """SchemaCore._remember as it was: a json.dumps/json.loads copy, the text made at once."""
    state, frozen_state, out = None, None, []
    for tick, result in enumerate(values):
        previous, before, fired, text = (max(tick - 1, 0), frozen_state), state, True, None
        try:
            if result is None:
                fired = False
            elif isinstance(result, str) and result == Memory.FORGET:
                state, fired = None, False
            else:
                state = json.loads(json.dumps(result, allow_nan=False))
            if state is not None:
                text = codec.encode_percept(tick, name, fired, state, (previous[0], before), plain=True)
        except (codec.CodecError, TypeError, ValueError):
            fired, text = False, None
        if state is not before:
            frozen_state = freeze(state)
        answer = codec.Percept(tick, name, fired, frozen_state if state is not None else None, previous)
        if text is None:
            text = codec.encode_percept(answer.tick, answer.sender, answer.fired, answer.percept, answer.previous)
        out.append((fired, repr(state), answer, text))
    return out


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(_data, st.none(), st.just(Memory.FORGET), st.just({"big": 10 ** 30})), max_size=6))
def test_a_memory_settles_and_encodes_as_with_a_json_copy(values):
    _SCRIPT[:] = values
    core = SchemaCore(_ScriptedMemory("m"), "robot", {}, lambda m: None, lambda k, m: None)
    core.reset(0)
    got = []
    for tick in range(len(values)):
        out = core.settle(Evaluate(tick, True, 1.0, {}, {}, {}, False, {}))
        got.append((out.fired, repr(core.state), core.answer, core.answer_text()))
    assert got == _old_memory_answers(values, "m")


def test_freeze_json_refuses_what_json_refuses_or_cannot_bound():
    for bad in (math.nan, [1, math.inf], {"a": MappingProxyType({})}, {(1, 2): 3}, np.float64(1.0),
                {math.nan: 1}):
        with pytest.raises(NotSure):
            freeze_json(bad)
    loop = []
    loop.append(loop)
    with pytest.raises(NotSure):
        freeze_json(loop)


def test_freeze_keeps_leaf_tuples_and_copies_the_rest():
    pixel = (1, 2, 3)
    data = {"pixels": [pixel, [4, 5, 6]], "nested": ((1, [2]),)}
    frozen = freeze(data)
    assert frozen["pixels"][0] is pixel                 # immutable already: shared
    assert frozen["pixels"][1] == (4, 5, 6)
    assert frozen["nested"] == ((1, (2,)),)
    assert thaw(frozen) == {"pixels": [[1, 2, 3], [4, 5, 6]], "nested": [[1, [2]]]}
    assert freeze(np.float64(2.5)) == 2.5 and freeze(True) is True


def test_context_takes_frozen_percepts_and_views_as_they_are():
    percept = freeze({"a": [1, 2]})
    levels = MappingProxyType({"s": 1.0})
    ctx = Context(tick=3, percepts={"p": percept}, levels=levels, percepts_frozen=True)
    assert ctx.percept("p") is percept and ctx.levels is levels
    plain = {"a": [1]}
    ctx = Context(tick=3, percepts={"p": plain}, levels={"s": 1.0})
    assert ctx.percept("p") == {"a": (1,)} and ctx.percept("p") is not plain
    with pytest.raises(TypeError):
        ctx.percept("p")["b"] = 1


def test_the_frameworks_context_is_the_keyword_one():
    warn = print
    percepts = {"p": freeze({"a": [1, 2]}), "q": None}
    for tick, start in ((0, 0), (7, 3), (10 ** 9 + 1, 5)):
        args = dict(tick=tick, start_tick=start, level=2, levels=MappingProxyType({"s": 1.0}),
                    weights=MappingProxyType({"s": 0.5}), params=freeze({"k": 1}), robot="r", name="n",
                    percepts=percepts, inputs=MappingProxyType({"x": 1}), warn=warn)
        ref = Context(**args, percepts_frozen=True)
        for ctx in (Context.settled(*args.values()), Context.settled(*{**args, "levels": {"s": 1.0}}.values())):
            assert type(ctx) is Context
            for key in Context.FIELDS:
                a, b = getattr(ctx, key), getattr(ref, key)
                assert a == b and type(a) is type(b), key
            assert ctx.percept("p") is percepts["p"] and ctx.stamp == codec.stamp_s(tick)
            assert sorted(vars(ctx)) == sorted(Context.FIELDS) == sorted(vars(ref))
            with pytest.raises(AttributeError):
                ctx.tick = 1


# ----------------------------------------------------------------------------- image_of

def test_camera_percept_carries_the_row_in_base64_and_image_of_reads_it_back():
    from sensor_msgs.msg import Image

    from schema_nodes.schemas import CameraSensor

    row = np.arange(3 * 5, dtype=np.uint8).reshape(1, 5, 3) * 17
    img = Image(height=1, width=5, encoding="rgb8", step=15, data=row.tobytes() + b"\x07")  # + partial pixel
    sensor = CameraSensor("camera_sensor")
    percept = sensor.evaluate(Context(tick=1, level=1.0, inputs={"image": img}, name="camera_sensor"))
    assert percept["width"] == 5 and percept["encoding"] == "rgb8"
    assert json.loads(json.dumps(percept)) == percept                 # plain JSON
    frozen = freeze(percept)
    image = shared.image_of(frozen)
    assert np.array_equal(image, row) and not image.flags.writeable
    assert shared.image_of(frozen) is image                          # converted once per percept
    assert shared.image_of({"width": 1, "data": "AAAA"}).shape == (1, 1, 3)    # 3 bytes: a pixel
    with pytest.raises(ValueError):
        shared.image_of({"width": 1, "data": "AAA="})                 # 2 bytes are none
    with pytest.raises(ValueError):
        shared.image_of({"width": 1, "data": "not base64!"})


def test_image_of_converts_a_frozen_percept_once_and_plain_ones_each_time():
    rows = [(10, 20, 30), (40, 50, 60)]
    frozen = freeze({"width": 2, "pixels": rows})
    a = shared.image_of(frozen)
    assert a is shared.image_of(frozen)
    b = shared.image_of(freeze({"width": 2, "pixels": rows}))
    assert shared.image_of(freeze({"pixels": (1, 2, 3)})).shape == (1, 1, 3)   # odd: the general way
    assert a.shape == (1, 2, 3) and a.dtype == np.uint8 and not a.flags.writeable
    assert np.array_equal(a, b)
    plain = {"width": 2, "pixels": [[1, 2, 3], [4, 5, 6]]}
    first = shared.image_of(plain)
    plain["pixels"][0][0] = 9                            # a plain dict may change in place
    assert shared.image_of(plain)[0, 0, 0] == 9 and first[0, 0, 0] == 1
    with pytest.raises((OverflowError, ValueError)):
        shared.image_of(freeze({"pixels": [(300, 0, 0)]}))


# ----------------------------------------------------------------------------- vision

def _world_and_images(n=150):
    from khepera_sim.config import load_config
    from khepera_sim.world import World
    from experiment_harness import runconfig
    cfg = runconfig.load("foraging")
    world = World(load_config(), robots=1, seed=4)
    rng = np.random.default_rng(11)
    images = []
    for i in range(n):
        x, y = rng.uniform(-0.45, 0.45, 2)
        world.set_pose(world.names[0], float(x), float(y), float(rng.uniform(-math.pi, math.pi)))
        images.append(world.sense()[world.names[0]].image.copy())
        if i % 10 == 0:
            images.append(rng.integers(0, 256, size=(1, 120, 3)).astype(np.uint8))
    return freeze(cfg["world"]), freeze(cfg["robot"]["camera"]), images


def _reference_classify(pal, image):
    # The straightforward form of Palette._classify (NaN-padded levels, nanmin, isfinite).
    p = np.asarray(image, dtype=float).reshape(-1, 3)
    dot = p @ pal.colours.T
    k = dot / pal.cc
    pp = (p * p).sum(axis=1)[:, None]
    r2 = np.maximum(pp - dot * k, 0.0)
    ok = (k >= pal.kmin) & (k <= pal.kmax)
    dk = np.abs(k[:, :, None] - pal.levels[None, :, :])
    near = np.nanmin(np.where(np.isnan(dk), np.inf, dk), axis=2) <= pal.level_tol
    ok &= near | ~pal.is_discrete
    thr = 4.0 * pal.noise_sd * 1.4143 + 0.06 * np.sqrt(pp)
    ok &= r2 <= thr * thr
    cost = np.where(ok, r2 + pal.priority, np.inf)
    cls = np.argmin(cost, axis=1)
    w = np.arange(len(cls))
    return np.where(np.isfinite(cost[w, cls]), cls, -1), k[w, cls]


def test_vision_fast_paths_are_bit_identical_to_plain_numpy():
    world, camera, images = _world_and_images()
    pal = vision.palette(world, 3.0)
    for image in images:
        cls, kk, _, px = pal._classify(image)
        ref_cls, ref_k = _reference_classify(pal, image)
        assert np.array_equal(cls, ref_cls) and np.array_equal(kk, ref_k)
        runs = vision._runs_from(cls, kk, px, pal, 120, math.radians(120))
        for r in runs:
            s, e = r["start"], r["end"]
            assert r["brightness"] == float(np.median(kk[s:e + 1]))
            assert np.array_equal(r["colour"], px[s:e + 1].mean(axis=0))
        for r in range(len(px) - 1):
            for at_start in (True, False):
                run = {"start": r, "end": r + (1 if at_start else 0)}
                ref = (px[run["start"]:min(run["start"] + 2, run["end"] + 1)] if at_start else
                       px[max(run["end"] - 1, run["start"]):run["end"] + 1]).mean(axis=0)
                assert np.array_equal(vision._edge_colour(px, run, at_start), ref)
                assert vision._edge_colour_row(px.tolist(), run, at_start) == tuple(ref.tolist())


def test_compiled_classification_is_the_numpy_one_bit_for_bit():
    world, camera, images = _world_and_images(60)
    pal = vision.palette(world, 3.0)
    rng = np.random.default_rng(21)
    images += [rng.integers(0, 256, size=(1, 120, 3)).astype(np.uint8) for _ in range(300)]
    images += [np.full((1, 120, 3), v, dtype=np.uint8) for v in (0, 1, 128, 255)]
    assert vision._classify_kernel() is not None
    for image in images:
        p = np.asarray(image, dtype=float).reshape(-1, 3)
        dot = p @ pal.colours.T
        got, ref = pal._classify(image), pal._classify_numpy(p, dot, np.add.reduce(p * p, axis=1))
        for a, b in zip(got, ref):
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _reference_edge_u(pixels, last_left, first_right, colour_left, colour_right):
    # edge_u in numpy, as it was written before edge_u_rows (a 3-vector dot per pixel).
    u = float(last_left)
    d = colour_right - colour_left
    dd = float(d @ d)
    for j in range(last_left, first_right + 1):
        u += 1.0 - vision._mix_of(pixels[j], colour_left, d, dd)
    return min(max(u, last_left + 0.0), first_right + 1.0)


def test_edges_in_python_floats_are_the_numpy_edges():
    rng = np.random.default_rng(8)
    shades = (1.0, 0.85, 0.7, 0.92, 0.55, 1 / 3)
    for _ in range(4000):
        px = rng.integers(0, 256, size=(12, 3)).astype(float)
        a = int(rng.integers(0, 9))
        b = a + int(rng.integers(1, 3))
        left = rng.integers(0, 256, size=3) * shades[int(rng.integers(0, 6))]        # inexact colours too
        right = (px[b] + px[min(b + 1, 11)]) / 2 if rng.random() < 0.5 else rng.integers(0, 256, size=3) * 0.85
        ref = _reference_edge_u(px, a, b, left, right)
        assert vision.edge_u(px, a, b, left, right) == ref
        assert vision.edge_u_rows(px.tolist(), a, b, tuple(left.tolist()), tuple(right.tolist())) == ref
    assert vision.edge_u(px, 2, 3, px[2], px[2]) == _reference_edge_u(px, 2, 3, px[2], px[2])   # dd = 0


def test_compiled_resection_is_the_numpy_one_bit_for_bit():
    """The kernels of resect (the svd and the Gauss-Newton steps) against _resect_numpy, on
    noisy and outlier bearings, repeated points, a point at the pose and few iterations.
    Bit for bit with the pinned numpy and scipy (numba's linear algebra is scipy's LAPACK)."""
    assert localization.compiled(localization._gauss_newton_loop, localization._GAUSS_NEWTON_SIGNATURE) is not None
    rng = np.random.default_rng(13)
    solved = 0
    for t in range(3000):
        n = int(rng.integers(3, 13))
        pose = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-math.pi, math.pi)])
        points = rng.uniform(-0.7, 0.7, size=(n, 2))
        if t % 50 == 0:
            points[0] = pose[:2]                              # rho^2 below its floor
        if t % 70 == 0:
            points[1] = points[2]
        d = points - pose[:2]
        beta = np.arctan2(d[:, 1], d[:, 0]) - pose[2] + rng.normal(size=n) * (0.005 if t % 3 else 0.3)
        beta = (beta + math.pi) % (2 * math.pi) - math.pi
        iterations = 8 if t % 5 else int(rng.integers(0, 4))
        ref = localization._resect_numpy(beta, points, iterations)
        got = localization.resect(beta, points, iterations)
        assert (got is None) == (ref is None)
        if ref is not None:
            solved += 1
            assert all(a.tobytes() == b.tobytes() for a, b in zip(got, ref)), t
    assert solved > 2900
    assert localization.resect(np.array([0.1, 0.2, np.nan]), np.ones((3, 2))) is None
    same = localization.resect(np.zeros(3), np.zeros((3, 2)))               # all points at one place
    ref = localization._resect_numpy(np.zeros(3), np.zeros((3, 2)))
    assert (same is None) == (ref is None) and (ref is None or all(a.tobytes() == b.tobytes() for a, b in zip(same, ref)))


def test_compiled_run_table_is_the_python_runs_bit_for_bit():
    world, camera, images = _world_and_images(80)
    pal = vision.palette(world, 3.0)
    rng = np.random.default_rng(17)
    images += [rng.integers(0, 256, size=(1, 120, 3)).astype(np.uint8) for _ in range(100)]
    assert vision._run_table_kernel() is not None
    for image in images:
        cls, kk, _, px = pal.classify(image)
        for max_gap in (0, 1, 2):
            got = vision._run_table(cls, px, max_gap)
            ref = vision._runs_python(cls, px, max_gap)
            assert list(zip(*got)) == ref
            assert all(type(v) is float for v in got[3] + got[4])
        # the finders read the table: the same answers as from the runs' dicts
        runs = vision.colour_runs(image, world, camera)
        feeders = [r for r in runs if r["label"] in (vision.FEEDER_FULL, vision.FEEDER_EMPTY)]
        found = vision.find_feeder(image, world, camera)
        assert (found is None) == (not feeders)
        if feeders:
            widest = max(feeders, key=lambda r: r["width"])
            assert (found["bearing"], found["width"], found["full"], found["clipped"]) == (
                widest["bearing"], widest["width"], widest["label"] == vision.FEEDER_FULL,
                widest["clipped_left"] or widest["clipped_right"])
        names = {r["label"][len("landmark:"):] for r in runs if r["label"].startswith("landmark:")}
        assert set(vision.visible_landmarks(image, world, camera)) == names


def test_compiled_panel_split_is_the_python_one():
    world, camera, images = _world_and_images(40)
    pal = vision.palette(world, 3.0)
    rng = np.random.default_rng(19)
    for image in images:
        cls, _, K, _ = pal.classify(image)
        split = localization._panel_split_kernel(K)
        assert split is not None
        for _ in range(30):
            s = int(rng.integers(0, 120))
            e = int(rng.integers(s, min(s + 40, 120)))
            j = int(rng.integers(0, K.shape[1]))
            levels = sorted(rng.choice([0.55, 0.7, 0.85, 1.0, float(K[s, j])], size=2, replace=False))
            assert split(K, j, s, e, *levels) == localization._panel_split(K, j, s, e, *levels)


def test_run_colours_of_non_integer_pixels_fall_back_to_means():
    px = np.array([[0.5, 1.25, 2.0], [0.1, 0.2, 0.3], [7.0, 8.0, 9.0]])
    segments, keep = [(0, 1), (2, 2)], [True, True]
    got = vision._run_colours(px, segments, keep)
    assert np.array_equal(got[0], px[0:2].mean(axis=0)) and np.array_equal(got[1], px[2:3].mean(axis=0))


def test_best_split_matches_the_cumsum_form():
    rng = np.random.default_rng(3)
    for n in range(0, 30):
        for _ in range(20):
            side = rng.integers(0, 2, size=n)
            right_before = np.concatenate(([0], np.cumsum(side)))
            err = right_before + (n - np.arange(n + 1)) - (right_before[-1] - right_before)
            assert localization._best_split(side) == (int(np.argmin(err)), int(err[np.argmin(err)]))


def test_plain_corner_windows_match_the_pixel_loop():
    world, camera, images = _world_and_images(60)
    world = thaw(world)
    world["landmarks"] = world["landmarks"][:1]        # unmarked corners to find
    pal = vision.palette(world, 3.0)
    geo = localization.LandmarkGeometry(world)
    assert geo.plain_corners
    wall = pal.index[vision.WALL]
    tol = float(pal.level_tol[wall])
    rng = np.random.default_rng(5)
    for image in images:
        cls, _, K, px = pal.classify(image)
        kwall = K[:, wall].copy()
        for i in rng.integers(0, len(kwall), size=20):       # force plain-corner patterns
            kwall[i] = geo.plain_corners[0]["s_left"] if i % 2 else geo.plain_corners[0]["s_right"]
        for need in (1, 2, 3):
            got = localization._plain_corner_features(cls, kwall, px, wall, pal.colours[wall], geo, tol,
                                                      len(cls), need)
            ref = []
            for pc in geo.plain_corners:
                if abs(pc["s_left"] - pc["s_right"]) < 2 * tol:
                    continue
                on_l = (cls == wall) & (np.abs(kwall - pc["s_left"]) <= tol)
                on_r = (cls == wall) & (np.abs(kwall - pc["s_right"]) <= tol)
                for c in range(need, len(cls) - need + 1):
                    if on_l[c - need:c].all() and on_r[c:c + need].all():
                        u = vision.edge_u(px, c - 1, c, pal.colours[wall] * pc["s_left"],
                                          pal.colours[wall] * pc["s_right"])
                        ref.append((u, pc["corner"], "plain_corner", None))
            assert got == ref


# ----------------------------------------------------------------------------- ROS


@pytest.mark.timeout(60)
def test_counted_publisher_follows_subscribers_that_come_and_go():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from schema_nodes.node import CountedPublisher
    from schema_nodes.qos import LOCKSTEP_QOS
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        executor = SingleThreadedExecutor(context=context)
        pub_node = rclpy.create_node("counted_pub", context=context)
        sub_node = rclpy.create_node("late_sub", context=context)
        executor.add_node(pub_node)
        executor.add_node(sub_node)
        pub = CountedPublisher(pub_node, String, "/counted/topic", LOCKSTEP_QOS)
        assert pub.count == 0
        got = []
        sub = sub_node.create_subscription(String, "/counted/topic", lambda m: got.append(m.data), LOCKSTEP_QOS)
        deadline = __import__("time").monotonic() + 10
        while pub.count < 1 and __import__("time").monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)    # the matched event, no refresh()
        assert pub.count == 1
        pub.publish(String(data="hello"))
        while not got and __import__("time").monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert got == ["hello"]
        sub_node.destroy_subscription(sub)
        while pub.count > 0 and __import__("time").monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert pub.count == 0 and pub.refresh() == 0
    finally:
        rclpy.shutdown(context=context)


@pytest.mark.timeout(90)
def test_a_late_observer_gets_the_activations_of_later_ticks():
    """Single hosting with the local bus: nobody listens at first, so nothing is written;
    an observer that subscribes mid-run gets every activation from then on."""
    import time

    from rclpy.node import Node
    from std_msgs.msg import String

    from schema_nodes.examples import FREE, LockstepDriver, toy_graph
    from schema_nodes.hosting import Host
    from schema_nodes.qos import LOCKSTEP_QOS

    graph = toy_graph()
    ticks = 400
    holder = {}

    def driver(ctx):
        holder["d"] = LockstepDriver(ctx, graph.robot, [FREE] * ticks, start_tick=1,
                                     expected_acks=graph.schema_count())
        return holder["d"]

    with Host(graph, mode="single", extra_nodes=[driver]) as host:
        d = holder["d"]
        assert host.spin_until(lambda: len(d.commands) >= 50, 60)
        seen = []
        late = Node("late_observer", context=host.context, start_parameter_services=False, enable_rosout=False)
        late.create_subscription(String, f"/{graph.robot}/move_drive/activation",
                                 lambda m: seen.append(json.loads(m.data)["tick"]), LOCKSTEP_QOS)
        host.executor.add_node(late)
        joined = len(d.commands)
        assert host.spin_until(lambda: d.done, 60)
        host.spin_until(lambda: seen and seen[-1] >= ticks, 60)     # the last ones on their way (hang guard)
        host.executor.remove_node(late)
        late.destroy_node()
    assert seen, "the late subscriber got nothing"
    first = seen[0]
    assert first <= joined + 60                       # matched within a few ticks
    assert seen == list(range(first, ticks + 1))      # and from then on every tick


@pytest.mark.timeout(90)
def test_local_inputs_without_an_in_process_source_fall_back_to_dds():
    from schema_nodes.examples import LockstepDriver, toy_expected, toy_graph, toy_script
    from schema_nodes.hosting import Host
    from schema_nodes.node import SchemaNode

    graph = toy_graph()
    holder = {}

    def driver(ctx):   # publishes the IR topics over DDS and has no attach_local_inputs
        holder["d"] = LockstepDriver(ctx, graph.robot, toy_script(), start_tick=5,
                                     expected_acks=graph.schema_count())
        return holder["d"]

    with Host(graph, mode="single", extra_nodes=[driver], local_inputs=True) as host:
        sensors = [n for n in host.nodes if isinstance(n, SchemaNode) and n.kind == "sensor"]
        assert sensors and all(n._input_subs for n in sensors)
        assert host.bus.input_topics == frozenset()
        assert host.spin_until(lambda: holder["d"].done, 60)
    got = [(round(lin, 9), round(ang, 9)) for _, lin, ang in holder["d"].commands]
    assert got == [(lin, ang) for lin, ang, _, _ in toy_expected()]


@pytest.mark.timeout(120)
def test_in_process_sensor_inputs_give_the_same_trial_and_still_publish():
    import time

    from geometry_msgs.msg import TwistStamped
    from rclpy.node import Node
    from sensor_msgs.msg import BatteryState, Range

    from khepera_sim.qos import LOCKSTEP_QOS
    from schema_nodes.node import SchemaNode
    from experiment_harness import runconfig
    from experiment_harness.session import Session

    cfg = runconfig.load("foraging")
    results, commands = {}, {}
    for local in (True, False):
        seen = {"ir": {}, "energy": {}, "cmd": {}}

        def watcher(ctx, seen=seen):
            node = Node("input_watcher", context=ctx, start_parameter_services=False, enable_rosout=False)
            node.create_subscription(Range, "/khepera1/ir_0",
                                     lambda m: seen["ir"].setdefault(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                                                                     m.range), LOCKSTEP_QOS)
            node.create_subscription(BatteryState, "/khepera1/energy",
                                     lambda m: seen["energy"].setdefault(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                                                                         m.charge), LOCKSTEP_QOS)
            node.create_subscription(TwistStamped, "/khepera1/cmd_vel",
                                     lambda m: seen["cmd"].setdefault(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                                                                      (m.twist.linear.x, m.twist.angular.z,
                                                                       "#" in m.header.frame_id)), LOCKSTEP_QOS)
            return node

        with Session("foraging", "approach_general_feeder_position", cfg, duration=4.0, seed=2,
                     extra_nodes=[watcher], local_inputs=local) as session:
            sensors = [n for n in session.host.nodes if isinstance(n, SchemaNode) and n.kind == "sensor"]
            delivered = {"ir": {}, "energy": {}}
            if local:
                assert all(not n._input_subs for n in sensors)        # no DDS subscriptions
                assert "/khepera1/ir_0" in session.host.bus.input_topics
                bus = session.host.bus
                real = bus.deliver_inputs

                def spy(messages, real=real):
                    for topic, msg in messages:
                        ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                        if topic == "/khepera1/ir_0":
                            delivered["ir"].setdefault(ns, msg.range)
                        elif topic == "/khepera1/energy":
                            delivered["energy"].setdefault(ns, msg.charge)
                    real(messages)
                bus.deliver_inputs = spy
            else:
                assert all(n._input_subs for n in sensors)
            summary = session.run_trial()
            session.host.spin_until(lambda: False, 0.3)
            time.sleep(0.05)
            session.host.spin_until(lambda: False, 0.2)
            schema_nodes = [n for n in session.host.nodes if isinstance(n, SchemaNode)]
            clock_subs = [n for n in schema_nodes if any(s.topic_name == "/clock" for s in n.subscriptions)]
            assert all(n.get_parameter("use_sim_time").value for n in schema_nodes)
            if local:
                # set in-process: the last tick published (the trial ended after stepping it)
                assert not clock_subs
                last = session.sim.world.stamp_ns - session.sim.world.tick_ns
                assert {n.get_clock().now().nanoseconds for n in schema_nodes} == {last}
            else:
                assert len(clock_subs) == len(schema_nodes)
        assert summary["command_timeouts"] == 0 and not summary["disturbed"]
        results[local] = (summary["trajectory_sha256"], summary["feedings"])
        commands[local] = seen["cmd"]
        assert len(seen["ir"]) >= 60 and len(seen["energy"]) >= 60   # still published on DDS
        assert len(seen["cmd"]) >= 60 and all(signed for _, _, signed in seen["cmd"].values())
        if local:
            common = set(seen["ir"]) & set(delivered["ir"])
            assert len(common) >= 60
            # what the sensors got in-process is what a DDS subscriber reads (float32 fields)
            assert all(seen["ir"][k] == delivered["ir"][k] for k in common)
            assert all(seen["energy"][k] == delivered["energy"][k] for k in set(seen["energy"]) & set(delivered["energy"]))
    assert results[True] == results[False]
    common = set(commands[True]) & set(commands[False])
    assert len(common) >= 60 and all(commands[True][k] == commands[False][k] for k in common)


@pytest.mark.timeout(120)
def test_a_simulator_delivering_in_process_writes_its_other_topics_to_subscribers_only():
    """The pose, which no sensor of the foraging graph reads: in single hosting not written
    to DDS while nobody subscribes, written every tick while a default-QoS subscriber (what
    ``ros2 topic echo`` makes) listens; the same trial either way."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node

    from experiment_harness import runconfig
    from experiment_harness.session import Session

    cfg = runconfig.load("foraging")
    runs = {}
    for watched in (False, True):
        heard = []

        def echo(ctx, heard=heard):
            node = Node("pose_echo", context=ctx, start_parameter_services=False, enable_rosout=False)
            node.create_subscription(PoseStamped, "/khepera1/pose", heard.append, 10)
            return node
        with Session("foraging", "approach_general_feeder_position", cfg, duration=3.0, seed=2,
                     extra_nodes=[echo] if watched else []) as session:
            pose = session.sim._outs["khepera1"]["pose"]
            assert pose.gated and not pose.local
            writes = []
            real = pose.write
            pose.write = lambda data, real=real: (writes.append(data), real(data))
            summary = session.run_trial()
            session.host.spin_until(lambda: len(heard) >= len(writes), 10.0)
        runs[watched] = summary["trajectory_sha256"]
        if watched:
            assert len(writes) >= 40 and len(heard) == len(writes)
        else:
            assert writes == [] and not heard
    assert runs[True] == runs[False]


@settings(max_examples=300, deadline=None)
@given(tick=st.integers(min_value=0, max_value=2**53), sender=st.text(min_size=1, max_size=20),
       level=st.floats(allow_nan=False, allow_infinity=False),
       active=st.booleans(), suppresses=st.lists(st.text(min_size=1, max_size=12), max_size=5))
def test_hand_formatted_activation_and_suppression_equal_the_generic_json(tick, sender, level, active, suppresses):
    import json
    generic = {"separators": (",", ":"), "allow_nan": False}
    assert codec.encode_activation(tick, sender, level) == json.dumps(
        {"tick": tick, "stamp": codec.stamp_s(tick), "sender": sender, "level": float(level)}, **generic)
    assert codec.encode_suppression(tick, sender, active, suppresses) == json.dumps(
        {"tick": tick, "stamp": codec.stamp_s(tick), "sender": sender, "active": active,
         "suppresses": sorted(suppresses)}, **generic)
    back = codec.decode_activation(codec.encode_activation(tick, sender, level))
    assert (back.tick, back.level) == (tick, float(level))
    # again: the per-tick and per-sender pieces come from the caches now
    assert codec.encode_activation(tick, sender, level) == json.dumps(
        {"tick": tick, "stamp": codec.stamp_s(tick), "sender": sender, "level": float(level)}, **generic)
    assert codec.encode_suppression(tick, sender, active, tuple(suppresses)) == json.dumps(
        {"tick": tick, "stamp": codec.stamp_s(tick), "sender": sender, "active": active,
         "suppresses": sorted(suppresses)}, **generic)


_JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False)
                     | st.text(max_size=8),
                     lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
                     max_leaves=12)


@settings(max_examples=300, deadline=None)
@given(tick=st.integers(min_value=0, max_value=2**40), sender=st.text(min_size=1, max_size=20),
       fired=st.booleans(), percept=_JSON, previous=st.none() | st.tuples(st.integers(0, 2**40), _JSON))
def test_hand_formatted_percepts_equal_the_generic_json(tick, sender, fired, percept, previous):
    import json
    data = {"tick": tick, "stamp": codec.stamp_s(tick), "sender": sender, "fired": fired, "percept": percept}
    if previous is not None:
        data["previous"] = {"tick": previous[0], "percept": previous[1]}
    expected = json.dumps(data, separators=(",", ":"), allow_nan=False)
    frozen_previous = None if previous is None else (previous[0], freeze(previous[1]))
    assert codec.encode_percept(tick, sender, fired, percept, previous) == expected
    assert codec.encode_percept(tick, sender, fired, freeze(percept), frozen_previous) == expected


def test_frozen_percepts_encode_as_their_thawed_data():
    import json
    value = {"pose": {"x": 0.5, "y": -0.25}, "landmarks": {"north_east": {"bearing": 0.1}}, "rgb": [[1, 2, 3]]}
    frozen = freeze(value)
    assert codec.encode_percept(7, "position_sense", True, frozen, (6, frozen)) == json.dumps(
        {"tick": 7, "stamp": codec.stamp_s(7), "sender": "position_sense", "fired": True, "percept": value,
         "previous": {"tick": 6, "percept": value}}, separators=(",", ":"), allow_nan=False)
    with pytest.raises(codec.CodecError, match="not JSON-able"):
        codec.encode_percept(7, "s", True, freeze({"x": float("nan")}))
