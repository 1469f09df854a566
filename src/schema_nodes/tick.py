"""The per-schema tick protocol as a plain state machine (no ROS; unit-testable).

For every tick ``k`` a schema collects one report from each of its *sources*
(activation levels), each *waited-for* schema (actuators wait for every sink of the
graph), each *suppressor* (drives: the drives that can suppress it) and, for sensors,
each simulator *input*. Once complete it decides: below threshold or suppressed ->
evaluate as "not firing"; otherwise request the percepts it needs and evaluate once they
answered.

A source is waited for until it reports or is known to be gone (:meth:`TickProtocol.gone`:
a killed node, announced with the tick it died at; :meth:`TickProtocol.left`: a node that
left the ROS graph): wall time never decides a healthy run. ``silent_timeout`` /
``percept_timeout`` are a last resort for a source that is alive
but stuck: it then counts as not firing and the tick is reported as degraded
(:class:`Degraded`), so the run says it was changed.

The machine never does I/O; it returns *actions* that the ROS wrapper (node.py) carries
out, and it is fed the answers back. Ticks are evaluated strictly in order.
"""
from typing import Dict, Iterable, List, NamedTuple, Optional

from . import codec

# How a requester reads a provider's answer (see Memory in schema.py).
PRECEDING = "preceding"             # provider settled this tick before us: its percept of tick k
MEMORY_CURRENT = "memory_current"   # memory preceding us: its state at the end of tick k
MEMORY_PREVIOUS = "memory_previous"  # memory not preceding us: its state at the end of tick k-1


class _NotLocal:
    """What :attr:`TickProtocol.local_answer` returns for a provider not hosted in-process."""

    def __repr__(self):
        return "NOT_LOCAL"


NOT_LOCAL = _NotLocal()


class Request(NamedTuple):
    """Ask ``providers`` for their percepts for ``tick``."""
    tick: int
    providers: tuple


class Evaluate(NamedTuple):
    """Tick ``tick`` is settled: run the schema (``run``) or report not firing."""
    tick: int
    run: bool
    level: float
    levels: dict
    percepts: dict
    inputs: dict
    suppressed: bool
    reports: dict            # drive -> (active, suppresses) for this tick


class Log(NamedTuple):
    """A warning for the wrapper to print (already de-duplicated)."""
    key: object
    message: str


class Degraded(NamedTuple):
    """A last-resort timeout settled ``tick`` without a live source's report: the trial is
    degraded (the wrapper reports it, see docs/interfaces.md, "Degraded trials")."""
    tick: int
    reason: str


class ProtocolSpec(NamedTuple):
    """Static description of one schema's role in the tick protocol."""
    name: str
    kind: str
    threshold: float
    sources: Dict[str, float]                 # activation source -> weight
    waits: tuple = ()                         # activation reports waited for, not summed
    suppressors: tuple = ()                   # drives whose suppression report we wait for
    providers: Dict[str, str] = {}            # provider -> PRECEDING | MEMORY_*
    inputs: tuple = ()                        # sensor input keys
    silent_timeout: float = 30.0              # last resort (wall s), see the module docstring
    percept_timeout: float = 20.0
    topic_providers: tuple = ()               # direct sources read from their percept topic

    @classmethod
    def from_graph(cls, graph, name: str, silent_timeout: float = 30.0, percept_timeout: float = 20.0,
                   inputs: Iterable[str] = (), percept_topics: bool = True) -> "ProtocolSpec":
        """Derive the spec of schema ``name`` from a (validated) graph.

        ``percept_topics``: read the percepts of preceding providers that are also direct
        activation sources from their percept topic (published, when they fire, before
        their activation) instead of a service round trip - same answer, one hop less.
        """
        schema = graph.schemas[name]
        kind = graph.kind(name)
        waits, suppressors = (), ()
        if kind == "actuator":
            # Every sink reports k before the wheels move: nothing of this robot is still
            # working on k when the simulator advances (so percept answers are deterministic).
            waits = tuple(s for s in graph.sinks() if graph.kind(s) != "actuator" and s not in graph.sources(name))
            suppressors = tuple(d for d in graph.names("drive") if name in graph.descendants(d))
        elif kind == "drive":
            suppressors = tuple(graph.suppressors(name))
        providers = {}
        ancestors = graph.ancestors(name)
        for prov in graph.providers(name):
            if graph.kind(prov) == "memory":
                providers[prov] = MEMORY_CURRENT if prov in ancestors else MEMORY_PREVIOUS
            else:
                providers[prov] = PRECEDING
        sources = dict(graph.sources(name))
        topic_providers = tuple(p for p, m in providers.items() if m == PRECEDING and p in sources) \
            if percept_topics else ()
        return cls(name, kind, schema.threshold, sources, waits, suppressors, providers,
                   tuple(inputs), silent_timeout, percept_timeout, topic_providers)


# Reports more than this many ticks ahead of the last settled tick are refused: in lockstep a
# source is at most one tick ahead, so such a stamp is hostile or corrupt; kept, it would be
# settled by the silent timeout and make every real tick look stale.
MAX_AHEAD = 64


class _TickBuffer:
    """Everything received for one tick."""

    __slots__ = ("tick", "first_seen", "levels", "waits", "reports", "inputs", "missing", "requesting",
                 "request_time", "pending", "percepts", "decision", "published")

    def __init__(self, tick: int, now: float, missing: int):
        self.tick = tick
        self.first_seen = now
        # Reports still to come (sources, waits, suppressors, inputs): only known names are
        # stored, each once, so the tick is complete at 0. Why a count: completeness is
        # checked on every report (~100 per tick in a foraging graph).
        self.missing = missing
        self.levels: Dict[str, float] = {}
        self.waits: Dict[str, float] = {}
        self.reports: Dict[str, tuple] = {}
        self.inputs: Dict[str, object] = {}
        self.requesting = False
        self.request_time = 0.0
        self.pending: set = set()
        self.percepts: Dict[str, object] = {}
        self.published: Dict[str, object] = {}    # percept-topic messages of this tick
        self.decision = None


class TickProtocol:
    """State machine of one schema: feed it messages, carry out the actions it returns."""

    def __init__(self, spec: ProtocolSpec):
        self.spec = spec
        self._sources = set(spec.sources)
        self._waits = set(spec.waits) - self._sources
        self._suppressors = set(spec.suppressors)
        self._inputs = set(spec.inputs)
        self._topic_providers = set(spec.topic_providers)
        # Fixed per schema; _advance runs for every report, so read these once here.
        self._expected = len(self._sources) + len(self._waits) + len(self._suppressors) + len(self._inputs)
        self._weights = tuple(spec.sources.items())
        self._provider_modes = tuple(spec.providers.items())
        self._sensor, self._drive = spec.kind == "sensor", spec.kind == "drive"
        # ``local_answer(provider)``: the answer an in-process provider's get_percept would give
        # now (None: it is dead), or NOT_LOCAL. Read when the tick completes, with no Request:
        # the tick is complete only once every provider that precedes us settled it, and
        # nothing of the robot starts the next tick before we settle this one, so the answer
        # is the one a round trip would bring (double-buffered answers are read by tick).
        self.local_answer = None
        self.reset(None)

    # ------------------------------------------------------------------ trial
    def reset(self, start_tick: Optional[int]) -> None:
        """New trial: clear every buffer; drop ticks below ``start_tick`` (None: accept all)."""
        self.start_tick = start_tick
        self.last_done: Optional[int] = None if start_tick is None else start_tick - 1
        self._buffers: Dict[int, _TickBuffer] = {}
        self._silent: set = set()       # sources currently logged as silent (log once)
        self._mute: set = set()         # providers currently logged as not answering
        self._gone: Dict[str, int] = {}  # schema -> first tick it cannot report (died before it)
        self._future = None             # latest refused far-future tick (to log)

    # ------------------------------------------------------------------ feeding
    def _buffer(self, tick: int, now: float) -> Optional[_TickBuffer]:
        buf = self._buffers.get(tick)
        if buf is not None:              # exists only if it passed the checks of _open
            buf.first_seen = now
            return buf
        return self._open(tick, now)

    def _open(self, tick: int, now: float) -> Optional[_TickBuffer]:
        """A buffer for a tick not open yet, or None for a refused one (stale, far future).
        The reports call it only for a tick's first report (~80 reports a tick)."""
        if self.last_done is not None and tick <= self.last_done:
            return None                  # stale: an old trial or a tick we already settled
        if self.start_tick is not None and tick < self.start_tick:
            return None
        if self.last_done is not None and tick > self.last_done + MAX_AHEAD:
            self._future = tick          # logged (rate-limited) by poll()
            return None
        buf = self._buffers[tick] = _TickBuffer(tick, now, self._expected)
        # The silent timeout runs from the *latest* report of the tick: a source that is late
        # because its own upstream timed out is not mistaken for a silent one.
        buf.first_seen = now
        return buf

    def _heard(self, source: str, out: List) -> None:
        if self._silent and source in self._silent:
            self._silent.discard(source)
            out.append(Log(("back", source), f"{self.spec.name}: source {source.split(':', 1)[-1]} "
                                             "reports again; waiting for it again"))

    def on_activation(self, sender: str, tick: int, level: float, now: float) -> List:
        """An activation report; returns actions."""
        out: List = []
        if sender in self._sources:
            is_source = True
        elif sender in self._waits:
            is_source = False
        else:
            return out
        if self._silent:
            self._heard(sender, out)     # even a stale report shows the source is alive
        buf = self._buffers.get(tick)          # _buffer, inline: the most frequent report
        if buf is not None:
            buf.first_seen = now
        else:
            buf = self._open(tick, now)
            if buf is None:
                return out
        got = buf.levels if is_source else buf.waits
        if sender not in got:
            got[sender] = float(level)
            buf.missing -= 1
        # Still missing a report that no known-silent or gone source could fill: nothing
        # can settle (the lower ticks wait for their own reports or percepts).
        if buf.missing > 0 and not self._silent and not self._gone:
            return out
        return self._advance(now, out)

    def on_suppression(self, sender: str, tick: int, active: bool, suppresses, now: float) -> List:
        """A drive's suppression report; returns actions."""
        out: List = []
        if sender not in self._suppressors:
            return out
        if self._silent:
            self._heard("suppression:" + sender, out)
        buf = self._buffer(tick, now)
        if buf is None:
            return out
        if sender not in buf.reports:
            buf.reports[sender] = (bool(active), tuple(suppresses))
            buf.missing -= 1
        if buf.missing > 0 and not self._silent and not self._gone:     # as on_activation
            return out
        return self._advance(now, out)

    def on_input(self, key: str, tick: int, message, now: float) -> List:
        """A sensor's simulator message of ``tick``; returns actions."""
        out: List = []
        if key not in self._inputs:
            return out
        if self._silent:
            self._heard("input:" + key, out)
        buf = self._buffer(tick, now)
        if buf is None:
            return out
        if key not in buf.inputs:
            buf.missing -= 1
        buf.inputs[key] = message        # latest wins: a sensor keeps only its latest reading
        if buf.missing > 0 and not self._silent and not self._gone:     # as on_activation
            return out
        return self._advance(now, out)

    def on_percept(self, provider: str, tick: int, answer: Optional[codec.Percept], now: float) -> List:
        """The answer (or None: failed) to a percept request made for ``tick``."""
        out: List = []
        if answer is not None:
            self._mute.discard(provider)  # it answers (even late): wait for it again
        buf = self._buffers.get(tick)
        if buf is None or not buf.requesting or provider not in buf.pending:
            return out                   # late answer after a timeout: ignored
        buf.pending.discard(provider)
        buf.percepts[provider] = self._read(provider, tick, answer, out)
        return self._advance(now, out)

    def on_published_percept(self, provider: str, answer: codec.Percept, now: float) -> List:
        """A percept-topic message of a provider we read by topic; returns actions."""
        out: List = []
        if provider not in self._topic_providers:
            return out
        buf = self._buffer(answer.tick, now)
        if buf is None:
            return out
        buf.published.setdefault(provider, answer)
        if buf.requesting and provider in buf.pending:
            buf.pending.discard(provider)
            buf.percepts[provider] = self._read(provider, answer.tick, answer, out)
        return self._advance(now, out)

    def _read(self, provider: str, tick: int, answer, out: List):
        """The percept a requester at ``tick`` uses from ``answer`` (double-buffering rules)."""
        if answer is None:
            return None
        mode = self.spec.providers.get(provider, PRECEDING)
        if mode == MEMORY_PREVIOUS:
            if answer.tick < tick:
                return answer.percept            # the memory has not started tick k yet
            if answer.tick == tick:          # it settled k already: its state at the end of k-1
                return None if answer.previous is None else answer.previous[1]
        elif answer.tick == tick:
            if mode == MEMORY_CURRENT:
                return answer.percept            # memory state at the end of k, fired or not
            return answer.percept if answer.fired else None
        out.append(Log(("tick", provider), f"percept of {provider} is for tick {answer.tick}, "
                                             f"expected {tick}; treating as not fired"))
        return None

    # ------------------------------------------------------------------ gone sources
    def gone(self, schema: str, tick: int, now: float) -> List:
        """Schema ``schema`` died before tick ``tick`` (a kill announced with its tick): from
        ``tick`` on it counts as not firing (level 0, not active, percept None) at once.
        Deterministic: every report it made for earlier ticks was settled before it died."""
        out: List = []
        if schema in self._gone and self._gone[schema] <= tick:
            return out
        if not (schema in self._sources or schema in self._waits or schema in self._suppressors
                or schema in self.spec.providers):
            return out                   # not ours to wait for
        self._gone[schema] = tick
        for buf in self._buffers.values():
            if buf.tick >= tick and buf.requesting and schema in buf.pending:
                buf.pending.discard(schema)
                buf.percepts[schema] = None
        out.append(Log(("gone", schema), f"{self.spec.name}: {schema} is gone from tick {tick}; "
                                          "counting it as not firing"))
        return self._advance(now, out)

    def left(self, schema: str, now: float) -> List:
        """Schema ``schema``'s node has left the ROS graph (it cannot report again): gone from
        the first tick it has not reported to us, and that tick is degraded (nothing
        announced the loss at a simulated time, so the trial was disturbed)."""
        if schema in self._gone or self.last_done is None:
            return []
        tick = self.last_done + 1
        while tick in self._buffers and self._reported(self._buffers[tick], schema):
            tick += 1
        out = self.gone(schema, tick, now)
        if schema in self._gone:
            out.insert(0, Degraded(tick, f"{self.spec.name}: {schema} left the ROS graph"))
        return out

    def refusal(self, sender: str, tick: int) -> str:
        """Why a report of ``sender`` for ``tick`` that did not come by its route is refused,
        in words: stale, far future, a duplicate, or else that the sender reports in-process."""
        if (self.last_done is not None and tick <= self.last_done) or \
                (self.start_tick is not None and tick < self.start_tick):
            return f"stale: tick {self.last_done} is settled"
        if self.last_done is not None and tick > self.last_done + MAX_AHEAD:
            return f"more than {MAX_AHEAD} ticks ahead of tick {self.last_done}"
        buf = self._buffers.get(tick)
        if buf is not None and (sender in buf.levels or sender in buf.waits or sender in buf.reports):
            return f"a duplicate: {sender} reported tick {tick} already"
        return f"{sender} is hosted in this process and reports in-process"

    @property
    def has_gone(self) -> bool:
        """Whether some schema we wait for is gone in this trial."""
        return bool(self._gone)

    def started(self, tick: int, now: float) -> List:
        """The simulator has begun ``tick`` (its clock says so). A tick whose every report
        would come from gone schemas gets none, so nothing would open it: it is opened and
        settled here (not firing), up to ``tick``. Returns actions."""
        out: List = []
        if not self._gone or self.last_done is None or self._inputs:
            return out
        names = self._sources | self._waits | self._suppressors
        first = self.last_done + 1
        for t in range(first, min(tick, self.last_done + MAX_AHEAD) + 1):
            if t in self._buffers or not names or not all(self._is_gone(n, t) for n in names):
                break
            self._buffer(t, now)
        return self._advance(now, out)

    def _reported(self, buf: _TickBuffer, name: str) -> bool:
        """Whether everything ``name`` owes us for ``buf``'s tick has arrived."""
        if (name in self._sources and name not in buf.levels) or (name in self._waits and name not in buf.waits):
            return False
        if name in self._suppressors and name not in buf.reports:
            return False
        return not (buf.requesting and name in buf.pending)

    def _is_gone(self, name: str, tick: int) -> bool:
        """Whether report ``name`` (a source, "suppression:<drive>" or a provider) cannot come."""
        first = self._gone.get(name.split(":", 1)[-1] if name.startswith("suppression:") else name)
        return first is not None and tick >= first

    # ------------------------------------------------------------------ timeouts
    def poll(self, now: float) -> List:
        """Apply timeouts (silent sources, unanswered percept requests); returns actions."""
        out: List = []
        if self._future is not None:
            out.append(Log(("future",), f"{self.spec.name}: ignoring a report for tick {self._future}, more than "
                                        f"{MAX_AHEAD} ticks ahead of tick {self.last_done}"))
            self._future = None
        buf = self._lowest()
        if buf is None:
            return out
        spec = self.spec
        if buf.decision is None and now - buf.first_seen >= spec.silent_timeout:
            missing = self._missing(buf)
            for name in sorted(missing):
                label = name.split(":", 1)[-1]
                if name not in self._silent:
                    self._silent.add(name)
                    out.append(Log(("silent", name), f"{spec.name}: source {label} silent for tick {buf.tick} "
                                                      f"(>{spec.silent_timeout:g} s), treating as not firing"))
                out.append(Degraded(buf.tick, f"{spec.name}: source {label} silent (>{spec.silent_timeout:g} s)"))
                self._settle_silent(buf, name)
        if buf.requesting and now - buf.request_time >= spec.percept_timeout:
            for prov in sorted(buf.pending):
                if prov not in self._mute:
                    self._mute.add(prov)
                    out.append(Log(("mute", prov), f"{spec.name}: percept service of {prov} did not answer "
                                                    f"within {spec.percept_timeout:g} s, treating as not fired"))
                out.append(Degraded(buf.tick, f"{spec.name}: percept of {prov} unanswered "
                                              f"(>{spec.percept_timeout:g} s)"))
                buf.percepts[prov] = None
            buf.pending.clear()
        return self._advance(now, out)

    def muted(self, provider: str) -> bool:
        """True while ``provider``'s percept service is known not to answer (timed out before)."""
        return provider in self._mute

    def _fill_known_silent(self, buf: _TickBuffer) -> bool:
        """Gone sources, and known-silent ones (timed out on an earlier tick, not heard since),
        count as level 0 at once instead of after another timeout; True if that completes
        the tick. A known-silent source is a degraded tick again (the wrapper reports a
        trial's first degraded tick; later ones are the same fault)."""
        missing = self._missing(buf)
        if not missing or not all(n in self._silent or self._is_gone(n, buf.tick) for n in missing):
            return False
        for name in missing:
            self._settle_silent(buf, name)
        return True

    def _settle_silent(self, buf: _TickBuffer, name: str) -> None:
        """Record a silent source's report for this tick as 'not firing'."""
        label = name.split(":", 1)[-1]
        if name.startswith("suppression:"):
            got, key, value = buf.reports, label, (False, ())
        elif name.startswith("input:"):
            got, key, value = buf.inputs, label, None
        else:
            got, key, value = buf.levels if name in self._sources else buf.waits, name, 0.0
        if key not in got:             # only missing names come here; counted once anyway
            got[key] = value
            buf.missing -= 1

    def _missing(self, buf: _TickBuffer) -> set:
        missing = (self._sources - set(buf.levels)) | (self._waits - set(buf.waits))
        missing |= {"suppression:" + d for d in self._suppressors - set(buf.reports)}
        missing |= {"input:" + k for k in self._inputs - set(buf.inputs)}
        return missing

    def _lowest(self) -> Optional[_TickBuffer]:
        buffers = self._buffers
        if not buffers:
            return None
        # Usually one tick is open: no min() over the keys then.
        return buffers[min(buffers)] if len(buffers) > 1 else next(iter(buffers.values()))

    # ------------------------------------------------------------------ deciding
    def _advance(self, now: float, out: List) -> List:
        """Settle as many ticks, in order, as the received reports allow."""
        spec = self.spec
        buffers = self._buffers
        while True:
            if not buffers:
                return out
            # _lowest, inline: usually one tick is open
            buf = buffers[min(buffers)] if len(buffers) > 1 else next(iter(buffers.values()))
            if not buf.requesting:
                if buf.missing > 0:
                    if not (self._silent or self._gone) or not self._fill_known_silent(buf):
                        return out
                suppressed = False
                if self._sensor:
                    run = all(buf.inputs.get(k) is not None for k in spec.inputs)
                    level = 1.0 if run else 0.0
                else:
                    levels = buf.levels
                    level = 0                 # summed in the sources' order, as sum() would
                    for s, weight in self._weights:
                        level += weight * levels.get(s, 0.0)
                    if self._drive:
                        for active, targets in buf.reports.values():
                            if active and spec.name in targets:
                                suppressed = True
                                break
                    run = not suppressed and level >= spec.threshold
                buf.decision = (run, level, suppressed)
                wanted = []
                awaited = []
                if run:
                    local = self.local_answer
                    for prov, mode in self._provider_modes:
                        # Skip requests to direct sources that reported level 0: they did
                        # not fire, so their percept is None anyway (saves a round trip).
                        if mode == PRECEDING and prov in buf.levels and buf.levels[prov] == 0.0:
                            buf.percepts[prov] = None
                        elif self._gone and self._is_gone(prov, buf.tick):
                            buf.percepts[prov] = None        # dead: it cannot answer
                        elif prov in self._topic_providers:
                            if prov in buf.published:
                                buf.percepts[prov] = self._read(prov, buf.tick, buf.published[prov], out)
                            else:
                                awaited.append(prov)     # fired: its percept message is on the way
                        else:
                            answer = NOT_LOCAL if local is None else local(prov)
                            if answer is NOT_LOCAL:
                                wanted.append(prov)
                            else:
                                buf.percepts[prov] = self._read(prov, buf.tick, answer, out)
                if wanted or awaited:
                    buf.requesting = True
                    buf.request_time = now
                    # Providers known not to answer are still asked (an answer un-mutes them)
                    # but not waited for: "did not fire" at once, not after another timeout.
                    buf.pending = {p for p in wanted if p not in self._mute} | set(awaited)
                    for prov in wanted:
                        if prov in self._mute:
                            buf.percepts[prov] = None
                    if wanted:
                        out.append(Request(buf.tick, tuple(wanted)))
                    continue
            elif buf.pending:
                return out
            run, level, suppressed = buf.decision
            del self._buffers[buf.tick]
            self.last_done = buf.tick
            # The buffer is gone: its dicts are handed over as they are (no copies).
            out.append(Evaluate(buf.tick, run, level, buf.levels, buf.percepts, buf.inputs,
                                suppressed, buf.reports))
