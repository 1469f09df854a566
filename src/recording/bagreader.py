"""Read a recorded run back: messages of a bag, and the project's topics as arrays.

:func:`messages` yields ``(topic, msgtype, log_time_ns, message)`` from a rosbag2 directory
through rosbags' AnyReader (Jazzy typestore), or - for an MCAP bag whose recorder never
closed it (no footer) - through the streaming MCAP reader, so analysis works on a killed
run's bag even before ``record.py --reindex``.

:func:`load_run` collects what the analysis needs, keyed by robot, with every time as a
tick (``round(stamp_ns / 64e6)``, docs/interfaces.md), never the bag's log time:

- ``pose[robot]``: ticks, x, y, yaw (``/<robot>/pose``)
- ``energy[robot]``: ticks, charge, present (``/<robot>/energy``, BatteryState)
- ``injury[robot]``: ticks, injury, strength, threshold (``/<robot>/injury``)
- ``drive[robot]``: [(tick, drive, competence)] (``/<robot>/drive_in_control``)
- ``activation[robot][schema]``: ticks, levels (``/<robot>/<schema>/activation``)
- ``events``: the ``/sim/events`` dicts; ``trials``: the ``/sim/trial`` dicts
- ``run_config``: ``/run/config`` (or metadata custom_data ``run_config``)
- ``counts``: messages per topic; ``last_tick``: the newest tick seen
"""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

TICK_NS = 64_000_000
TICK_S = TICK_NS / 1e9

_POSE = re.compile(r"^/([^/]+)/pose$")
_ENERGY = re.compile(r"^/([^/]+)/energy$")
_INJURY = re.compile(r"^/([^/]+)/injury$")
_DRIVE = re.compile(r"^/([^/]+)/drive_in_control$")
_ACTIVATION = re.compile(r"^/([^/]+)/(.+)/activation$")
_GLOBAL = ("/sim/events", "/sim/trial", "/run/config", "/clock")


def tick_of(stamp):
    """Tick of a builtin_interfaces/Time (or ns int, or float seconds)."""
    if isinstance(stamp, int):
        ns = stamp
    elif isinstance(stamp, float):
        ns = stamp * 1e9
    else:
        ns = stamp.sec * 1_000_000_000 + stamp.nanosec
    return int(round(ns / TICK_NS))


def metadata(bag):
    """The ``rosbag2_bagfile_information`` dict of ``bag/metadata.yaml``."""
    from ruamel.yaml import YAML
    return YAML(typ="safe").load((Path(bag) / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]


def _typestore():
    from .recorder import typestore
    return typestore()


def messages(bag, topics=None, wanted=None):
    """Yield (topic, msgtype, log_time, msg) in log-time order; ``topics``: names to read
    (None: all), or ``wanted``: a predicate on the topic name."""
    bag = Path(bag)
    keep = (lambda t: t in topics) if topics is not None else (wanted or (lambda t: True))
    from rosbags.highlevel import AnyReader
    try:
        reader = AnyReader([bag], default_typestore=_typestore())
        reader.open()
    except Exception as err:  # noqa: BLE001 - an unclosed MCAP bag: stream it
        info = metadata(bag)
        if info.get("storage_identifier") != "mcap":
            raise
        yield from _stream_mcap(bag / info["relative_file_paths"][0], keep, err)
        return
    try:
        conns = [c for c in reader.connections if keep(c.topic)]
        for conn, log_time, raw in reader.messages(connections=conns):
            yield conn.topic, conn.msgtype, log_time, reader.deserialize(raw, conn.msgtype)
    finally:
        reader.close()


def _stream_mcap(path, keep, _err):
    from .repair import read_mcap_stream
    store = _typestore()
    schemas, channels, msgs, _ = read_mcap_stream(path)
    chan = {cid: (ch.topic, schemas[ch.schema_id].name) for cid, ch in channels.items()
            if ch.schema_id in schemas and keep(ch.topic)}
    for cid, log_time, data in sorted(msgs, key=lambda m: m[1]):
        if cid in chan:
            topic, msgtype = chan[cid]
            yield topic, msgtype, log_time, store.deserialize_cdr(data, msgtype)


@dataclass
class Run:
    """A recorded run, see the module docstring."""
    pose: dict = field(default_factory=dict)
    energy: dict = field(default_factory=dict)
    injury: dict = field(default_factory=dict)
    drive: dict = field(default_factory=dict)
    activation: dict = field(default_factory=dict)
    events: list = field(default_factory=list)
    trials: list = field(default_factory=list)
    run_config: dict | None = None
    counts: dict = field(default_factory=dict)
    last_tick: int | None = None
    first_tick: int | None = None
    malformed: dict = field(default_factory=dict)

    @property
    def robots(self):
        names = set(self.pose) | set(self.energy) | set(self.drive) | set(self.activation)
        for trial in self.trials:
            names.update(trial.get("robots") or [])
        return sorted(names)


def _wanted(topic):
    return (topic in _GLOBAL or bool(_POSE.match(topic) or _ENERGY.match(topic)
                                     or _INJURY.match(topic) or _DRIVE.match(topic)
                                     or _ACTIVATION.match(topic)))


def _json(msg, topic, bad):
    try:
        value = json.loads(msg.data)
        return value if isinstance(value, dict) else None
    except ValueError:
        bad[topic] = bad.get(topic, 0) + 1
        return None


def load_run(bag):
    """Read ``bag`` into a :class:`Run` (see the module docstring)."""
    run = Run()
    pose, energy, injury, act = {}, {}, {}, {}
    bad = {}
    first = last = None

    def seen(k):
        nonlocal first, last
        first = k if first is None or k < first else first
        last = k if last is None or k > last else last

    for topic, _msgtype, _t, msg in messages(bag, wanted=_wanted):
        run.counts[topic] = run.counts.get(topic, 0) + 1
        if topic == "/clock":
            seen(tick_of(msg.clock))
        elif topic == "/sim/events":
            ev = _json(msg, topic, bad)
            if ev is not None:
                run.events.append(ev)
        elif topic == "/sim/trial":
            tr = _json(msg, topic, bad)
            if tr is not None and tr not in run.trials:
                run.trials.append(tr)
        elif topic == "/run/config":
            cfg = _json(msg, topic, bad)
            if cfg is not None:
                run.run_config = cfg
        elif m := _POSE.match(topic):
            k = tick_of(msg.header.stamp)
            seen(k)
            q = msg.pose.orientation
            yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
            pose.setdefault(m.group(1), []).append((k, msg.pose.position.x,
                                                    msg.pose.position.y, yaw))
        elif m := _ENERGY.match(topic):
            k = tick_of(msg.header.stamp)
            seen(k)
            energy.setdefault(m.group(1), []).append((k, msg.charge, float(msg.present)))
        elif m := _INJURY.match(topic):
            injury.setdefault(m.group(1), []).append(
                (tick_of(msg.header.stamp), msg.vector.x, msg.vector.y, msg.vector.z))
        elif m := _DRIVE.match(topic):
            d = _json(msg, topic, bad)
            if d is not None and "tick" in d:
                run.drive.setdefault(m.group(1), []).append(
                    (int(d["tick"]), d.get("drive"), d.get("competence")))
        elif m := _ACTIVATION.match(topic):
            a = _json(msg, topic, bad)
            if a is not None and "tick" in a:
                act.setdefault(m.group(1), {}).setdefault(m.group(2), []).append(
                    (int(a["tick"]), float(a.get("level", 0.0))))
    if run.run_config is None:
        try:
            text = (metadata(bag).get("custom_data") or {}).get("run_config")
            run.run_config = json.loads(text) if text else None
        except (OSError, ValueError, KeyError):
            pass
    run.pose = {r: _columns(v, ("ticks", "x", "y", "yaw")) for r, v in pose.items()}
    run.energy = {r: _columns(v, ("ticks", "charge", "present")) for r, v in energy.items()}
    # Vector3Stamped: x = injury so far, y = injury received in the last tick, z = own strength.
    run.injury = {r: _columns(v, ("ticks", "injury", "received", "strength"))
                  for r, v in injury.items()}
    run.activation = {r: {s: _columns(v, ("ticks", "levels")) for s, v in d.items()}
                      for r, d in act.items()}
    for ev in run.events:
        if isinstance(ev.get("tick"), (int, float)):
            seen(int(ev["tick"]))
    run.first_tick, run.last_tick = first, last
    run.malformed = bad
    return run


def _columns(rows, names):
    rows.sort(key=lambda r: r[0])
    arr = np.array(rows, dtype=float).reshape(-1, len(names))
    out = {n: arr[:, i] for i, n in enumerate(names)}
    out["ticks"] = out["ticks"].astype(np.int64)
    return out
