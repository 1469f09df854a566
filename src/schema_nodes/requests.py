"""A schema node's outstanding get_percept calls, each sent again while unanswered (no ROS
here; unit-testable).

A service client can see a server before the server has matched the client's response
reader; rmw_fastrtps then drops the answer after waiting 100 ms for that match
(ros2/rmw_fastrtps#390, #467), and a first request at a trial's start on a busy machine can
go unanswered for good. :class:`PerceptRequests` tells the node which calls to send again:
one still unanswered ``resend_after`` wall seconds after it was sent, then after twice that,
and so on. Sending again never changes a trajectory: a provider answers from its last
settled tick, and it cannot settle a later tick while a requester still waits on this one
(the simulator's next tick waits for the actuator, which waits for every schema), so every
answer to the same request is the same answer. Only ``percept_timeout`` (tick.py), a last
resort, gives up on a provider.
"""
from typing import Dict, Iterator, List, NamedTuple, Tuple

RESEND_AFTER = 1.0      # [s] wall time before an unanswered request is sent again (then doubling)

Key = Tuple[int, str]   # (tick, provider)


class Pending(NamedTuple):
    """One call in flight: its future, when to send it again, the wait before that."""
    future: object
    due: float
    wait: float


class PerceptRequests:
    """{(tick, provider): Pending}: the calls a node has in flight."""

    def __init__(self, resend_after: float = RESEND_AFTER):
        self.resend_after = resend_after
        self._pending: Dict[Key, Pending] = {}

    def __len__(self) -> int:
        return len(self._pending)

    def __iter__(self) -> Iterator[Key]:
        return iter(list(self._pending))

    def sent(self, key: Key, future, now: float) -> None:
        """A first request for ``key`` went out at ``now``."""
        self._pending[key] = Pending(future, now + self.resend_after, self.resend_after)

    def resent(self, key: Key, future, now: float) -> None:
        """``key`` was sent again at ``now`` (it replaces the earlier call); the next wait doubles."""
        wait = 2.0 * self._pending[key].wait
        self._pending[key] = Pending(future, now + wait, wait)

    def answered(self, key: Key) -> None:
        self._pending.pop(key, None)

    def due(self, now: float) -> List[Tuple[Key, object]]:
        """(key, future to withdraw) of every call unanswered past its time (sorted: the
        order of the resends does not depend on the order of the requests)."""
        return [(key, p.future) for key, p in sorted(self._pending.items())
                if now >= p.due and not p.future.done()]

    def withdraw(self, keep=lambda key: False) -> List[Tuple[Key, object]]:
        """Forget every call but those ``keep(key)`` holds; returns (key, future) of each
        (for the client's remove_pending_request)."""
        gone = [key for key in self._pending if not keep(key)]
        return [(key, self._pending.pop(key).future) for key in gone]
