"""A rosbag2 recorder node: raw subscriptions, public-API storage writers, crash-safe flushing.

Usage, standalone (what ``scripts/record.py`` does)::

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    rec = Recorder("runs/r1", all=True, run_info=run_info(seed=3, ...))
    ... spin ...; rec.close()

Embedded in a process that runs other nodes (one executor, e.g. EventsExecutor)::

    rec = Recorder(out_dir, topics=[...], run_info=info)
    executor.add_node(rec)           # next to the simulator / schema nodes
    try:
        executor.spin()
    finally:
        rec.close()                  # idempotent; also registered with atexit

Design (see also docs in scripts/record.py --help):

- Subscriptions are ``raw=True``: the CDR bytes are written as they are, nothing is
  deserialized. ``take="poll"`` (default): the subscriptions belong to a second node
  (``<name>_tap``) that no executor sees; a timer of the recorder node takes every pending
  sample every ``drain_period`` (20 ms) in one batch, sorts the batch by DDS reception time
  and hands it to the storage writer (:mod:`recording.storage`: the ``mcap`` library's
  ``Writer`` or Python's ``sqlite3``, public APIs only) - measured at about half the CPU of one executor
  callback per message. ``take="callback"``: an ordinary subscription callback per
  message. Either way the writing happens in the executor's thread (no writer thread, no
  queue between threads): an MCAP write is an append to an in-memory chunk.
- In-process taps (``local_taps=True``, the default): an embedded recorder also attaches
  to the :class:`schema_nodes.node.LocalBus` of the schema nodes of its context. A topic
  whose publishers are all nodes on such a bus and whose type is std_msgs/String
  (activation, percept, suppression, drive in control, trial acks in single-process
  hosting) is then recorded from the bus: every message a node publishes - or would
  publish over DDS if anything outside subscribed - is serialised here (the same CDR
  bytes DDS delivers: a String's CDR has no padding) and stamped
  with the wall clock DDS uses for ``received_timestamp``, and merged with the DDS
  samples in reception order at the next drain. No DDS subscription, hence no DDS write
  for those topics (the bus skips a write nobody outside reads). The bus's sources (an
  in-process simulator) are tapped the same way for the topics they offer
  (``tapped_types()``: per-tick sensor topics and /clock), with the CDR bytes they write
  to DDS (``khepera_sim.cdr``); the other topics (/sim/*, other processes) are
  subscribed as usual. A publisher that appears later outside the bus on a tapped topic
  is not recorded (a warning says so).
- No message lost: in the same process as the publishers (embedded), DDS delivery is
  synchronous and the reader history (``depth``, default 1000 per topic) holds whatever
  arrives between two drains, so a full-speed lockstep run is recorded completely (tested).
  A recorder in another process depends on the DDS transport: on a loaded machine a
  sample can be dropped in transit and a KEEP_LAST(100) writer that has moved on cannot
  resend it; the recorder then counts the hole from the publication sequence numbers
  (``gaps``, a warning of record.py, ``custom_data["recorder_gaps"]``).
- QoS: RELIABLE + TRANSIENT_LOCAL + KEEP_LAST(``depth``, default 1000) for topics whose
  publishers are all reliable/transient-local (the project's LOCKSTEP_QOS publishers);
  a topic with a volatile or best-effort publisher is subscribed volatile/best-effort so
  that it still matches. The deep reader history means a recorder that falls behind for
  a while loses nothing: samples wait in the DDS reader cache (it acknowledges them on
  arrival, so the publisher's depth-100 history is not what limits us).
- Log time (``clock="sim"``, the default): the sim time of the newest stamp the recorder
  has seen, from ``/clock`` or from the ``header.stamp`` of a stamped message (read from
  the first 12 bytes of the CDR, no deserialization). The simulator publishes the sensor
  messages of tick k (stamped t_k) before anything else of tick k, so every message of
  tick k - sensors, activations, cmd_vel, events - is logged at t_k, and log times never
  decrease, i.e. the bag's time order is the receive order. Messages received before any
  stamp get log time 0. ``clock="wall"``: the system time at reception (what
  ``ros2 bag record`` does without ``--use-sim-time``). The analysis never relies on log
  times: it uses the stamps and ticks inside the messages.
- Durability: every ``flush_period`` wall seconds the pending MCAP chunk is closed and the
  file flushed (``mcap.writer.Writer.flush``; sqlite3: the transaction is committed), and ``metadata.yaml`` is written
  at open and rewritten whenever a topic is added, so a recorder killed with SIGKILL
  leaves a bag whose flushed part is readable with a streaming MCAP reader and can be
  repaired into a complete bag with ``python scripts/record.py --reindex DIR``
  (:func:`recording.repair.reindex`). ``close()`` writes the MCAP summary and footer and
  the final ``metadata.yaml``.
"""
from __future__ import annotations

import atexit
import fnmatch
import importlib
import json
import operator
import os
import platform
import re
import socket
import struct
import subprocess
import sys
import threading
import time
import weakref
from collections import deque
from pathlib import Path
from typing import NamedTuple

import yaml

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from .storage import StorageError, open_storage

RUN_CONFIG_TOPIC = "/run/config"
# What scripts/analyze.py uses (plus cmd_vel): recording only these is much cheaper than
# --all in a schema run, where every activation/percept/suppression topic that has a
# subscriber must be published over DDS (schema_nodes skips unobserved topics).
ANALYSIS_TOPICS = ("/clock", "/sim/events", "/sim/trial", "/run/config", "/*/pose",
                   "/*/energy", "/*/injury", "/*/cmd_vel", "/*/drive_in_control")
ANALYSIS_TOPICS_WITH_ACTIVATION = ANALYSIS_TOPICS + ("/*/activation",)
STORAGES = ("mcap", "sqlite3")
BAG_VERSION = 9                      # rosbag2 metadata version written by Jazzy
DEFAULT_EXCLUDE = (r"^/parameter_events$",)
_STAMP_LE = struct.Struct("<iI").unpack_from     # header stamp at CDR offset 4 (little endian)
_CDR_LE = b"\x00\x01\x00\x00"                     # CDR encapsulation header, little endian
_U32_LE = struct.Struct("<I").pack
_first = operator.itemgetter(0)
# Schema nodes' topics are tapped as text only if std_msgs/String: its CDR has no padding,
# so the bytes made here are exactly DDS's (rclpy's serialize_message leaves padding bytes
# uninitialised, e.g. in a TwistStamped; the actuators' outputs go over DDS anyway, the
# simulator subscribes them). A bus source's taps hand over the very bytes it writes.
_TAPPED_TYPE = "std_msgs/msg/String"
_now_ns = time.time_ns                             # the clock of DDS received_timestamp


def string_cdr(text):
    """The CDR bytes of ``std_msgs/String(data=text)``, as rmw/DDS serialises them (what
    ``rclpy.serialization.serialize_message`` returns, about 8x faster)."""
    raw = text.encode()
    return b"".join((_CDR_LE, _U32_LE(len(raw) + 1), raw, b"\x00"))


_TYPESTORE = None
_TYPEINFO = {}


def typestore():
    """The rosbags typestore of ROS 2 Jazzy (message definitions and RIHS01 hashes)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_typestore
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


def type_info(msgtype):
    """(msgdef, rihs01, stamped) of ``pkg/msg/Name`` from the Jazzy typestore.

    ``stamped``: the message starts with a ``std_msgs/Header`` or a
    ``builtin_interfaces/Time``, so its CDR bytes 4..12 are the stamp (sec, nanosec).
    Raises KeyError for a type the typestore does not know.
    """
    info = _TYPEINFO.get(msgtype)
    if info is None:
        store = typestore()
        if msgtype not in store.fielddefs:
            raise KeyError(msgtype)
        msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
        fields = store.fielddefs[msgtype][1]
        stamped = bool(fields) and fields[0][1][0].name == "NAME" and fields[0][1][1] in (
            "std_msgs/msg/Header", "builtin_interfaces/msg/Time")
        info = _TYPEINFO[msgtype] = (msgdef, store.hash_rihs01(msgtype), stamped)
    return info


def yaml_safe_json(value):
    """Compact JSON with every space written as ``\\u0020``: a YAML emitter folds long
    scalars only at spaces, and ruamel.yaml (used by rosbags, which writes metadata.yaml when
    a bag is reindexed) corrupts
    a folded double-quoted scalar next to an escape (``\\n`` came back as ``\\ n``).
    ``json.loads`` reads it as usual."""
    return json.dumps(value, sort_keys=True, separators=(",", ":")).replace(" ", "\\u0020")


def stamp_ns(data):
    """Header stamp [ns] of a stamped message's CDR bytes (see :func:`type_info`)."""
    fmt = "<iI" if data[1] & 1 else ">iI"
    sec, nsec = struct.unpack_from(fmt, data, 4)
    return sec * 1_000_000_000 + nsec


def message_class(msgtype):
    """The rclpy message class of ``pkg/msg/Name`` (None if it cannot be imported)."""
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        return None
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError):
        return None


def run_info(config_files=(), **fields):
    """Run metadata for :class:`Recorder`: what is needed to reproduce a run.

    ``config_files``: paths of the configuration files used (world, robot, tree
    parameters, experiment); their *contents* are stored. Keyword fields are stored as
    given (e.g. ``seed=3, tree="foraging", strategy="random_wandering",
    hosting="one_process"``). ``command_line`` defaults to ``sys.argv``; ``cwd``, host,
    Python version, time and the git commit (if any) are added.
    """
    info = {
        "command_line": list(sys.argv),
        "cwd": os.getcwd(),
        "host": socket.gethostname(),
        "python": platform.python_version(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "ros_domain_id": os.environ.get("ROS_DOMAIN_ID"),
    }
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=5, cwd=os.path.dirname(os.path.abspath(__file__)))
        if commit.returncode == 0:
            info["git_commit"] = commit.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    files = {}
    for path in config_files:
        files[str(path)] = Path(path).read_text()
    info["config_files"] = files
    info.update(fields)
    return info


def _duration(d):
    ns = d.nanoseconds
    if ns <= 0 or ns >= 2_147_483_647 * 1_000_000_000:
        return (2_147_483_647, 4_294_967_295) if ns > 0 else (0, 0)
    return (ns // 1_000_000_000, ns % 1_000_000_000)


_POLICY_NAMES = {"SYSTEM_DEFAULT": "system_default", "KEEP_LAST": "keep_last", "KEEP_ALL": "keep_all",
                 "RELIABLE": "reliable", "BEST_EFFORT": "best_effort", "VOLATILE": "volatile",
                 "TRANSIENT_LOCAL": "transient_local", "AUTOMATIC": "automatic",
                 "MANUAL_BY_TOPIC": "manual_by_topic", "BEST_AVAILABLE": "best_available"}


def qos_dicts(profile):
    """rclpy QoSProfile -> rosbag2 version 9 offered_qos_profiles (a list of one dict)."""
    def name(policy):
        return _POLICY_NAMES.get(policy.name, "unknown")

    def span(d):
        sec, nsec = _duration(d)
        return {"sec": sec, "nsec": nsec}
    return [{"history": name(profile.history), "depth": int(profile.depth),
             "reliability": name(profile.reliability), "durability": name(profile.durability),
             "deadline": span(profile.deadline), "lifespan": span(profile.lifespan),
             "liveliness": name(profile.liveliness),
             "liveliness_lease_duration": span(profile.liveliness_lease_duration),
             "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions)}]


class Connection(NamedTuple):
    """A topic of the bag: its storage channel id, name, type, RIHS01 hash and QoS dicts."""
    id: int
    topic: str
    msgtype: str
    digest: str
    qos: list


PROJECT_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         history=HistoryPolicy.KEEP_LAST, depth=100)
STREAM_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                        history=HistoryPolicy.KEEP_LAST, depth=100)
# The project's latched topics (docs/interfaces.md, "QoS"): state a late reader still needs.
LATCHED_TOPICS = frozenset({"/sim/trial", "/sim/dead"})

_OPEN = weakref.WeakSet()


@atexit.register
def _close_all():
    for rec in list(_OPEN):
        try:
            rec.close()
        except Exception:  # noqa: BLE001 - best effort at interpreter exit
            pass


def _never_called(_msg):  # the tap node is in no executor
    raise AssertionError("poll-mode subscription callback called")


class RecorderError(RuntimeError):
    """Bad recorder arguments (existing output directory, unknown storage, ...)."""


class Recorder(Node):
    """Record topics into a rosbag2 directory ``out_dir`` (see the module docstring).

    Args:
        out_dir: bag directory to create (must not exist).
        topics: topic names to record; a dict ``{name: "pkg/msg/Type"}`` subscribes at
            once, a plain name as soon as a publisher of it appears in the graph; names
            with ``*?[`` are fnmatch patterns (``"/*/pose"``; ``*`` also matches ``/``),
            see :data:`ANALYSIS_TOPICS`.
        all: record every topic that appears (polls the graph every
            ``discovery_period`` s); ``exclude`` regexes are skipped
            (default: ``/parameter_events``).
        storage: "mcap" (default) or "sqlite3".
        run_info: dict of run metadata (see :func:`run_info`); stored as JSON in the bag's
            ``custom_data["run_config"]`` (plus flat string keys) and published latched
            on ``/run/config`` (std_msgs/String), which is recorded in the bag.
        clock: "sim" (log time = newest sim stamp seen) or "wall".
        depth: reader history depth (KEEP_LAST).
        flush_period: wall seconds between chunk flushes (crash safety).
        take: "poll" (batched takes from a node outside the executor, default) or
            "callback" (one subscription callback per message).
        context: the rclpy Context of the process's other nodes (None: default context).
        local_taps: record the topics of this process's schema-node LocalBuses from the
            bus instead of over DDS (see the module docstring); False: all over DDS.
        compression: None, or "zstd" / "lz4": MCAP chunk compression (not for sqlite3).

    Attributes: ``counts`` {topic: messages written}, ``gaps`` {topic: messages known to
    be missing}, ``subscribed_topics``, ``closed``. Methods: ``close()`` (idempotent,
    signal-safe), ``flush()``, ``drain()``, ``wait_for_topics(names, executor)``.
    """

    def __init__(self, out_dir, topics=None, all=False, storage="mcap", run_info=None, *,
                 node_name="recorder", namespace=None, clock="sim", depth=1000,
                 flush_period=0.5, discovery_period=0.25, exclude=DEFAULT_EXCLUDE,
                 context=None, compression=None, take="poll", drain_period=0.02,
                 local_taps=True):
        if storage not in STORAGES:
            raise RecorderError(f"unknown storage {storage!r}; valid: {', '.join(STORAGES)}")
        if clock not in ("sim", "wall"):
            raise RecorderError(f"unknown clock {clock!r}; valid: sim, wall")
        if take not in ("poll", "callback"):
            raise RecorderError(f"unknown take mode {take!r}; valid: poll, callback")
        if not topics and not all:
            raise RecorderError("nothing to record: give topics or all=True")
        out_dir = Path(out_dir)
        if out_dir.exists():
            raise RecorderError(f"output directory {out_dir} exists already; not overwriting")
        kwargs = {"context": context} if context is not None else {}
        if namespace:
            kwargs["namespace"] = namespace
        super().__init__(node_name, **kwargs)
        # poll mode: the subscriptions live on a second node that no executor ever sees;
        # DDS keeps their samples in the reader history until drain() takes them in
        # batches (about half the CPU of one executor callback per message).
        self._tap = Node(node_name + "_tap", start_parameter_services=False,
                         enable_rosout=False, **kwargs) if take == "poll" else None
        self._poll = take == "poll"

        self.out_dir = out_dir
        self.storage_id = storage
        self.all_topics = bool(all)
        self.clock_mode = clock
        self.depth = int(depth)
        self.take_mode = take
        self._taps = []                    # poll mode: (topic, subscription, class, conn, stamped)
        self._last_seq = {}                # topic -> last publication sequence number
        self.gaps = {}                     # topic -> messages missing (single-publisher topics)
        self._exclude = [re.compile(p) for p in (exclude or ())]
        self._lock = threading.Lock()
        self._close_requested = False
        self.closed = False
        self.error = None                  # the first OSError of a write (a full disk): writing stopped
        self._write_now = self._guarded(self._write)   # a write from an executor or bus callback
        self._sim_now = 0
        self.counts = {}                   # topic -> messages written
        self._conns = {}                   # topic -> Connection
        self._subs = {}                    # topic -> Subscription
        self._use_taps = bool(local_taps)
        self._buses = []                   # LocalBuses whose taps we are in
        self._sources = []                 # ... and their sources (the simulator)
        self._raw_types = {}               # topic -> type its source's taps deliver as CDR
        self._tapped = {}                  # topic -> tap entry (as in _taps) or False: not ours
        self._tap_pubs = {}                # tapped topic -> publishers seen at the last check
        self._pending = deque()            # (wall ns, entry, CDR) from the taps, until drain
        self._discoveries = 0
        self._wanted = {}                  # explicit topic -> type or None
        self._patterns = []                # fnmatch patterns ("/*/pose")
        self._warned = set()
        self._dirty = False
        self._last_flush = time.monotonic()
        self.run_info = dict(run_info) if run_info else None

        self._custom = {}                  # metadata.yaml custom_data
        self._connections = []             # Connection, in the order they were added
        self._tmin, self._tmax = 2 ** 63 - 1, 0     # log time range of what was written
        if self.run_info is not None:
            self._custom["run_config"] = yaml_safe_json(self.run_info)
            for key, value in self.run_info.items():
                text = str(value)
                if (key != "config_files" and isinstance(value, (str, int, float, bool))
                        and len(text) < 60 and "\\" not in text):
                    self._custom[str(key)] = text
        self._custom["recorder_clock"] = clock
        self.compression = compression
        try:
            self._bag = open_storage(out_dir, storage, compression)
        except StorageError as err:
            raise RecorderError(str(err)) from None
        _OPEN.add(self)
        self._write_metadata_snapshot()

        if self.run_info is not None:
            self._config_pub = self.create_publisher(
                String, RUN_CONFIG_TOPIC,
                QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL,
                           history=HistoryPolicy.KEEP_LAST, depth=1))
            msg = String(data=json.dumps(self.run_info, sort_keys=True))
            conn = self._add_connection(RUN_CONFIG_TOPIC, "std_msgs/msg/String", PROJECT_QOS)
            self._write(RUN_CONFIG_TOPIC, conn, False, serialize_message(msg))
            self._config_pub.publish(msg)

        if isinstance(topics, dict):
            self._wanted.update(topics)
        else:
            for name in topics or ():
                if any(c in name for c in "*?["):
                    self._patterns.append(name)
                else:
                    self._wanted[name] = None
        for name, msgtype in list(self._wanted.items()):
            if msgtype:
                self._subscribe(name, msgtype, None)
        self._attach_buses()
        self._discover()
        self._discovery_timer = self.create_timer(discovery_period, self._discover)
        self._flush_timer = self.create_timer(flush_period, self._guarded(self.flush))
        if take == "poll":
            self._drain_timer = self.create_timer(drain_period, self._guarded(self.drain))

    # ----------------------------------------------------------------- subscriptions
    @property
    def subscribed_topics(self):
        """Names of the topics the recorder is subscribed to (or writes itself)."""
        return sorted(set(self._subs) | set(self._conns))

    @property
    def tapped_topics(self):
        """Names of the topics recorded from an in-process LocalBus or its sources (not over DDS)."""
        return sorted(t for t, e in self._tapped.items() if e)

    def wait_for_topics(self, names, executor, timeout=10.0):
        """Spin ``executor`` until every topic in ``names`` is subscribed and matched."""
        deadline = time.monotonic() + timeout
        names = list(names)
        while time.monotonic() < deadline:
            if all(n in self._subs and self._subs[n].get_publisher_count() > 0
                   or n in self._conns and n not in self._subs for n in names):
                return True
            executor.spin_once(timeout_sec=0.05)
        return False

    def _want(self, name):
        if name in self._wanted:
            return True
        if self._patterns and any(fnmatch.fnmatchcase(name, p) for p in self._patterns):
            return True
        if not self.all_topics:
            return False
        if name == RUN_CONFIG_TOPIC and self.run_info is not None:
            return False           # our own /run/config is written directly
        return not any(p.search(name) for p in self._exclude)

    def _discover(self):
        if self.closed:
            return
        try:
            graph = self.get_topic_names_and_types()
        except Exception:  # noqa: BLE001 - context shutting down
            return
        self._attach_buses()
        self._discoveries += 1
        check = self._discoveries % 8 == 1          # foreign publishers on tapped topics: rarely
        for name, types in graph:
            if self._tapped.get(name):
                if check:
                    self._check_tapped(name)
                continue
            if name in self._subs or not self._want(name):
                continue
            if len(types) != 1:
                self._warn_once(name, f"topic {name} has several types {types}: not recorded")
                continue
            pubs = self.get_publishers_info_by_topic(name)
            if not pubs:
                continue           # subscriber-only topic: wait for a publisher
            self._subscribe(name, types[0], pubs)

    def _warn_once(self, key, text):
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)

    # ---------------------------------------------------------------- in-process taps
    def _attach_buses(self):
        """Join the taps of every LocalBus of our context (and of its sources) not joined yet."""
        if not self._use_taps or self.closed:
            return
        try:
            from schema_nodes.node import local_buses
        except ImportError:
            self._use_taps = False
            return
        for bus in local_buses(self.context):
            if not any(b is bus for b in self._buses):
                bus.taps.append(self._on_tap)
                self._buses.append(bus)
            for src in getattr(bus, "sources", ()):
                if not any(s is src for s in self._sources):
                    src.taps.append(self._on_raw_tap)
                    self._sources.append(src)
                    self._raw_types.update(src.tapped_types())

    def _detach_buses(self):
        for owner, tap in [(b, self._on_tap) for b in self._buses] + [(s, self._on_raw_tap) for s in self._sources]:
            try:
                owner.taps.remove(tap)
            except ValueError:
                pass
        self._buses, self._sources = [], []

    def _bus_nodes(self, name=None):
        """(namespace, name) of the nodes whose messages on topic ``name`` reach our taps:
        the schema nodes on our buses, and the sources offering ``name``."""
        nodes = [n for bus in self._buses for n in list(bus.nodes.values())]
        if name is None or name in self._raw_types:
            nodes += self._sources
        return {(n.get_namespace(), n.get_name()) for n in nodes}

    def _covered(self, pubs, name):
        """True if every publisher in ``pubs`` of topic ``name`` reaches our taps."""
        if not pubs or not self._buses:
            return False
        local = self._bus_nodes(name)
        return all((p.node_namespace, p.node_name) in local for p in pubs)

    def _check_tapped(self, name):
        """Warn if a publisher outside our buses appeared on tapped topic ``name``."""
        count = self.count_publishers(name)
        if count <= self._tap_pubs.get(name, 0):
            return
        self._tap_pubs[name] = count
        local = self._bus_nodes(name)
        foreign = [f"{p.node_namespace.rstrip('/')}/{p.node_name}"
                   for p in self.get_publishers_info_by_topic(name)
                   if (p.node_namespace, p.node_name) not in local]
        if foreign:
            self._warn_once(name + "#foreign", f"{name} is recorded from this process's schema bus: "
                            f"messages of {', '.join(foreign)} (outside it) are not recorded")

    def _tap_entry(self, name, msgtype, pubs):
        """Record ``name`` from the taps from now on; the entry is shaped as in _taps."""
        try:
            _, _, stamped = type_info(msgtype)
        except KeyError:
            self._warn_once(name, f"{msgtype} unknown to the Jazzy typestore: {name} not recorded")
            self._tapped[name] = False
            return False
        with self._lock:
            if self.closed:
                return False
            conn = self._conns.get(name) or self._add_connection(name, msgtype, pubs[0].qos_profile)
        entry = [name, None, None, conn, stamped, False, 0, conn.id]
        self._tapped[name] = entry
        self._tap_pubs[name] = len(pubs)
        return entry

    def _decide_tap(self, topic):
        """First tap message on ``topic`` before discovery saw it: tap it if wanted and covered.

        Also a graph discovery: the first trial ack (a tapped topic) comes before the
        simulator's first tick, so its topics are subscribed before anything is published
        on them (later they would arrive as TRANSIENT_LOCAL history, received late)."""
        self._discover()
        entry = self._tapped.get(topic)
        if entry is not None:
            return entry
        if topic not in self._subs and self._want(topic):
            try:
                pubs = self.get_publishers_info_by_topic(topic)
            except Exception:  # noqa: BLE001 - context shutting down
                pubs = []
            types = {p.topic_type for p in pubs}
            if self._covered(pubs, topic) and types in ({_TAPPED_TYPE}, {self._raw_types.get(topic)}):
                entry = self._tap_entry(topic, types.pop(), pubs)
        if not entry:
            self._tapped[topic] = False
        return entry

    def _on_tap(self, topic, text):
        """LocalBus tap: the data of a String a schema node on the bus published (or would have)."""
        entry = self._tapped.get(topic)
        if entry and self._poll:               # the ~50 calls per tick: string_cdr inlined
            raw = text.encode()
            self._pending.append((_now_ns(), entry, b"".join((_CDR_LE, _U32_LE(len(raw) + 1), raw, b"\x00"))))
            return
        self._tap_slow(topic, entry, text, True)

    def _on_raw_tap(self, topic, data):
        """A source's tap (the simulator): the CDR of a message it published (or would have)."""
        entry = self._tapped.get(topic)
        if entry and self._poll:
            self._pending.append((_now_ns(), entry, data))
            return
        self._tap_slow(topic, entry, data, False)

    def _tap_slow(self, topic, entry, data, text):
        """A tap message of a topic not decided yet, not ours, or in callback mode."""
        if entry is None:
            if self.closed:
                return
            entry = self._decide_tap(topic)
        if not entry:
            return
        if text:
            data = string_cdr(data)
        if self._poll:
            self._pending.append((_now_ns(), entry, data))
        else:                                  # callback mode: written at once, like DDS samples
            self._write_now(topic, entry[3], entry[4], data)

    def _subscribe(self, name, msgtype, pubs):
        tappable = msgtype == _TAPPED_TYPE or self._raw_types.get(name) == msgtype
        if tappable and pubs and self._use_taps and self._covered(pubs, name):
            if self._tap_entry(name, msgtype, pubs):
                return
        cls = message_class(msgtype)
        if cls is None:
            self._warn_once(name, f"cannot import {msgtype}: {name} not recorded")
            return
        try:
            _, rihs01, stamped = type_info(msgtype)
        except KeyError:
            self._warn_once(name, f"{msgtype} unknown to the Jazzy typestore: {name} not recorded")
            return
        if pubs:
            reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
            latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                          for p in pubs)
            offered = pubs[0].qos_profile
            for p in pubs:
                graph_hash = getattr(p, "topic_type_hash", None)
                if graph_hash is not None and str(graph_hash) not in (rihs01, "") \
                        and str(graph_hash).startswith("RIHS01_"):
                    self._warn_once(name + "#hash", f"{name}: publisher type hash {graph_hash}"
                                    f" differs from Jazzy's {rihs01}")
        else:
            # No publisher known yet: reliable + volatile matches any reliable writer, volatile
            # or transient-local (ROS convention); only the latched state topics are taken
            # transient-local, so a recorder started late still gets the current trial.
            reliable, latched = True, name in LATCHED_TOPICS
            offered = PROJECT_QOS if latched else STREAM_QOS
        qos = QoSProfile(
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
            history=HistoryPolicy.KEEP_LAST, depth=self.depth)
        with self._lock:
            if self.closed:
                return
            conn = self._conns.get(name) or self._add_connection(name, msgtype, offered)
        if self._tap is not None:
            sub = self._tap.create_subscription(cls, name, _never_called, qos, raw=True)
            self._subs[name] = sub
            single = pubs is not None and len(pubs) == 1
            self._taps.append([name, sub, cls, conn, stamped, single, 0, conn.id])
            return
        write = self._write_now

        def callback(data, _topic=name, _conn=conn, _stamped=stamped):
            write(_topic, _conn, _stamped, data)
        self._subs[name] = self.create_subscription(cls, name, callback, qos, raw=True)

    def _guarded(self, write):
        """``write`` for an executor callback: an OSError (a full disk, a file size limit)
        stops the recording and is kept in :attr:`error` for the run to report in one line,
        instead of coming out of the executor as a logged traceback."""
        def guarded(*args):
            if self.error is not None:
                return
            try:
                write(*args)
            except OSError as err:
                self.error = err
        return guarded

    def _add_connection(self, name, msgtype, offered):
        msgdef, rihs01, _ = type_info(msgtype)
        qos = qos_dicts(offered)
        cid = self._bag.add_connection(name, msgtype, msgdef, rihs01, qos)
        conn = Connection(cid, name, msgtype, rihs01, qos)
        self._connections.append(conn)
        self._conns[name] = conn
        self.counts[name] = 0
        self._dirty = True
        return conn

    # ------------------------------------------------------------------------ writing
    def _write(self, topic, conn, stamped, data):
        """Callback mode (and /run/config): write one message now."""
        if self.closed:
            return
        self._lock.acquire()
        try:
            if not self.closed:
                self._write_locked(topic, conn, stamped, data, None)
        finally:
            self._lock.release()
            if self._close_requested:
                self.close()

    def drain(self):
        """Poll mode: take every pending sample of every subscription, write them in
        reception order (DDS ``received_timestamp``), together with the messages from
        the in-process taps. Called by a timer every ``drain_period`` s, by flush() and
        by close()."""
        if self.closed or not (self._taps or self._pending):
            return
        if not self._lock.acquire(blocking=False):
            return
        try:
            if not self.closed:
                self._drain_locked()
        finally:
            self._lock.release()
            if self._close_requested:
                self.close()

    def _drain_locked(self):
        batch = []
        append = batch.append
        depth = self.depth
        for tap in self._taps:
            # tap: [topic, subscription, class, conn, stamped, single_publisher, last_seq, cid]
            handle = tap[1].handle
            cls = tap[2]
            n = 0
            try:
                with handle:
                    take = handle.take_message
                    for _ in range(depth):
                        got = take(cls, True)
                        if got is None:
                            break
                        info = got[1]
                        append((info["received_timestamp"], tap, got[0]))
                        n += 1
                        if tap[5]:
                            seq = info["publication_sequence_number"]
                            if tap[6] and seq > tap[6] + 1:
                                self.gaps[tap[0]] = self.gaps.get(tap[0], 0) + seq - tap[6] - 1
                            tap[6] = seq
            except Exception:  # noqa: BLE001 - subscription destroyed at shutdown
                pass
            if n:
                self.counts[tap[0]] += n
        pending = self._pending
        if pending:
            counts = self.counts
            popleft = pending.popleft
            for _ in range(len(pending)):      # (deque: a tap in another thread may append)
                item = popleft()
                append(item)
                counts[item[1][0]] += 1
        if not batch:
            return
        batch.sort(key=_first)                 # stable: ties keep the take / tap order
        if self.clock_mode != "sim":
            counts = self.counts
            for recv, tap, data in batch:
                counts[tap[0]] -= 1              # _write_locked counts it again
                self._write_locked(tap[0], tap[3], tap[4], data, recv)
            return
        # The hot path: sim-time log stamps (see _write_locked) for the whole batch, handed
        # to the storage in one call; log times never decrease within it.
        unpack = _STAMP_LE
        now = self._sim_now
        items = []
        add = items.append
        for _recv, tap, data in batch:
            if tap[4]:
                if data[1] == 1:
                    sec, nsec = unpack(data, 4)
                    t = sec * 1_000_000_000 + nsec
                else:
                    t = stamp_ns(data)
                if t > now:
                    now = t
            add((tap[7], now, data))
        self._bag.write_many(items)
        self._widen(items[0][1], now)
        self._sim_now = now

    def _widen(self, first, last):
        """Extend the bag's time range to cover [first, last] (ns)."""
        if first < self._tmin:
            self._tmin = first
        if last > self._tmax:
            self._tmax = last

    def _write_locked(self, topic, conn, stamped, data, recv_ns):
        if self.clock_mode == "sim":
            if stamped:
                t = stamp_ns(data)
                if t > self._sim_now:
                    self._sim_now = t
            t = self._sim_now
        else:
            t = recv_ns or time.time_ns()
        self._bag.write(conn.id, t, data)
        self._widen(t, t)
        self.counts[topic] += 1

    def flush(self):
        """Make everything written so far durable (chunk closed, file flushed/committed)."""
        if self.closed:
            return
        if not self._lock.acquire(blocking=False):
            return                      # a write is in progress; the next flush does it
        try:
            if self.closed:
                return
            self._drain_locked()
            self._bag.flush()                # MCAP: chunk closed, file flushed; sqlite3: commit
            if self._dirty:
                self._dirty = False
                self._write_metadata_snapshot()
            self._last_flush = time.monotonic()
        finally:
            self._lock.release()
            if self._close_requested:
                self.close()

    def _metadata(self):
        """The bag's metadata.yaml content (rosbag2 version 9), with the counts so far."""
        fname = self._bag.path.name
        count = sum(self.counts[c.topic] for c in self._connections)
        start = self._tmin if count else 0
        duration = max(0, self._tmax - self._tmin) if count else 0
        compressed = bool(self.compression)
        return {"rosbag2_bagfile_information": {
            "version": BAG_VERSION,
            "storage_identifier": self.storage_id,
            "relative_file_paths": [fname],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": c.topic, "type": c.msgtype, "serialization_format": "cdr",
                                    "offered_qos_profiles": c.qos, "type_description_hash": c.digest},
                 "message_count": self.counts[c.topic]}
                for c in self._connections],
            "compression_format": self.compression if compressed else "",
            "compression_mode": "storage" if compressed else "",
            "files": [{"path": fname, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": count}],
            "custom_data": dict(self._custom) or None,
            "ros_distro": "jazzy",
        }}

    def _write_metadata_snapshot(self):
        """metadata.yaml with the counts so far: written at open and whenever a topic is
        added, so that a bag whose recorder was killed still names its storage file,
        topics, types, hashes and run metadata.

        JSON is YAML (1.2; flow style, as yaml-cpp and ruamel.yaml read it) and takes
        ~0.1 ms, where a YAML emitter takes 5-200 ms of the run; close() writes the final
        metadata.yaml in block style, as rosbag2 does."""
        self._replace_metadata(json.dumps(self._metadata()) + "\n")

    def _replace_metadata(self, text):
        path = self.out_dir / "metadata.yaml"
        tmp = path.with_suffix(".yaml.tmp")
        tmp.write_text(text, "utf8")
        tmp.replace(path)

    # ---------------------------------------------------------------------- shutdown
    def close(self):
        """Finish the bag (MCAP summary + footer, metadata.yaml). Idempotent.

        Safe to call from a signal handler: if a write is in progress (in this thread,
        interrupted by the signal, or in another thread), the close happens right after
        that write. Returns True once the bag is closed.
        """
        if self.closed:
            return True
        if not self._lock.acquire(blocking=False):
            self._close_requested = True
            return False
        try:
            if self.closed:
                return True
            try:
                self._drain_locked()
            except Exception:  # noqa: BLE001 - context already shut down: keep what we have
                pass
            self.closed = True
            self._detach_buses()
            if self.gaps:   # messages that never reached us (publisher sequence numbers)
                self._custom["recorder_gaps"] = yaml_safe_json(self.gaps)
            text = yaml.safe_dump(self._metadata(), default_flow_style=False, sort_keys=False,
                                  width=float("inf"))
            self._bag.close(text)            # the storage keeps a copy (rosbag2 does too)
            self._replace_metadata(text)
            _OPEN.discard(self)
        finally:
            self._lock.release()
        return True

    def destroy_node(self):
        self.close()
        if self._tap is not None:
            self._tap.destroy_node()
            self._tap = None
        return super().destroy_node()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def close_on_signals(recorders, signals=None):
    """Install SIGINT/SIGTERM handlers that close ``recorders`` and then call the previous
    handler (default SIGINT: KeyboardInterrupt; default SIGTERM: SystemExit(143)).

    For a process whose own shutdown path does not reach ``Recorder.close()``. Note that
    rclpy (with its default signal handling) catches SIGINT/SIGTERM at the C level and
    makes ``spin()`` raise ``ExternalShutdownException``; closing in ``finally`` is then
    enough and this function is not needed.
    """
    import signal as _signal
    signals = signals or (_signal.SIGINT, _signal.SIGTERM)
    recs = list(recorders)

    for sig in signals:
        previous = _signal.getsignal(sig)

        def handler(signum, frame, _previous=previous):
            for rec in recs:
                rec.close()
            if callable(_previous):
                return _previous(signum, frame)
            if signum == _signal.SIGINT:
                raise KeyboardInterrupt
            raise SystemExit(128 + signum)
        _signal.signal(sig, handler)


__all__ = ["Recorder", "RecorderError", "run_info", "close_on_signals", "type_info",
           "stamp_ns", "RUN_CONFIG_TOPIC", "STORAGES"]
