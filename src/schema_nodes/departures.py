"""Which of the nodes a schema waits for have left the ROS graph (no ROS here; unit-testable).

A schema node hosted apart from some of its sources (another process: per-layer or
per-node hosting, or a user's schema run on its own) would otherwise wait for a source
that has stopped until its last-resort ``silent_timeout``. :class:`DepartureWatch` tells it
which sources left: a node is gone once it was seen in the graph and then is missing from
two looks in a row (the second look lets reports it sent before leaving be taken first).
The node looks only while a tick it owes the simulator makes no progress, so a healthy
run, where nobody leaves, is never changed by it; see SchemaNode._watch_departures.
"""
from typing import Iterable, List, Optional

# Wall seconds a due tick must stand still before the graph is looked at. Deciding when to
# look, never what happens: a node counts as gone only if it really left the graph.
LOOK_AFTER = 1.0


class DepartureWatch:
    """The graph names ("/ns/name") of the remote schemas one node waits for, and which left."""

    def __init__(self, watched: dict):
        self.watched = dict(watched)           # graph name -> schema name
        self._seen: set = set()
        self._absent: set = set()
        self._still: Optional[tuple] = None    # (last settled tick, since) while no progress

    def __bool__(self) -> bool:
        return bool(self.watched)

    def saw(self, present: Iterable[str]) -> None:
        """Record which watched nodes the graph shows (e.g. when a trial is acked)."""
        self._seen.update(n for n in present if n in self.watched)

    def due(self, last_done: Optional[int], clock_tick: int, now: float) -> bool:
        """Whether to look at the graph: tick ``last_done + 1`` has started (the simulated
        clock is past ``last_done``) and nothing has settled for LOOK_AFTER wall seconds."""
        if last_done is None or clock_tick <= last_done:
            self._still = None
            return False
        if self._still is None or self._still[0] != last_done:
            self._still = (last_done, now)
            self._absent.clear()
            return False
        return now - self._still[1] >= LOOK_AFTER

    def look(self, present: Iterable[str]) -> List[str]:
        """The schemas (names) that are gone, given the graph's nodes now: seen before, and
        missing from this look and the one before."""
        present = set(present)
        self.saw(present)
        gone = []
        for node, schema in self.watched.items():
            if node in present:
                self._absent.discard(node)
            elif node in self._seen:
                if node in self._absent:
                    gone.append(schema)
                self._absent.add(node)
        return gone
