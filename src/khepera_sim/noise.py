"""Seeded Gaussian noise, drawn in blocks (one numpy call per block, not per tick).

`NoiseStream`: one generator (a robot's wheels); `NoiseStreams`: one generator per robot
read together (the sensors of all robots, one view per tick)."""
from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np


class NoiseStream:
    """Standard-normal draws of a fixed shape per tick from one seeded generator.

    Draws come in blocks of `block` ticks: the sequence is identical to drawing tick by
    tick from the same generator stream, so results depend only on the seed.
    `as_floats`: next() gives nested lists of Python floats (the same values), which are
    cheaper than numpy scalars where a few draws feed scalar arithmetic.
    """

    def __init__(self, rng: np.random.Generator, shape, block: int = 256, as_floats: bool = False):
        self.rng, self.shape, self.block = rng, tuple(shape), block
        self.as_floats = as_floats
        self._buf = None
        self._i = block

    def next(self):
        """N(0,1) draws of `shape` for one tick (an array, or lists if `as_floats`)."""
        if self._i >= self.block:
            self._buf = self.rng.standard_normal((self.block,) + self.shape)
            if self.as_floats:
                self._buf = self._buf.tolist()
            self._i = 0
        out = self._buf[self._i]
        self._i += 1
        return out


# One thread for every prefetching NoiseStreams of the process: numpy draws with the GIL
# released, so the next block is filled on another core while the simulation runs.
_PREFETCH = None
_PREFETCH_LOCK = threading.Lock()


def _prefetcher() -> ThreadPoolExecutor:
    global _PREFETCH
    with _PREFETCH_LOCK:
        if _PREFETCH is None:
            _PREFETCH = ThreadPoolExecutor(max_workers=1, thread_name_prefix="noise-prefetch")
        return _PREFETCH


class NoiseStreams:
    """Several NoiseStreams of one shape (one seeded generator each) read together.

    Row j of next() is exactly what NoiseStream(rngs[j], shape, block).next() would give
    at the same call count: each generator fills its own slab of one (streams, block,
    *shape) array, so one tick's draws of all streams are a single view, not a stack.

    ``prefetch``: the next block is drawn in a background thread while this one is read
    (two buffers in turn). The draws are the same: each generator is only ever used by one
    fill at a time, block after block. Why: drawing is ~20% of a simulator tick, and a
    second core is often idle. A view returned by next() is valid until next() is called
    again (callers use it within the tick).
    """

    def __init__(self, rngs, shape, block: int = 256, prefetch: bool = False):
        self.rngs, self.shape, self.block = list(rngs), tuple(shape), block
        self._buf = np.empty((len(self.rngs), block) + self.shape)
        self._spare = np.empty_like(self._buf) if prefetch else None
        self._future = None
        self._all = list(range(len(self.rngs)))
        self._i = block

    def _fill(self, buf):
        for j, rng in enumerate(self.rngs):
            rng.standard_normal(out=buf[j])  # the same draws as a new array, no copy
        return buf

    def _next_block(self):
        if self._spare is None:
            self._fill(self._buf)
            return
        if self._future is None:          # the first block: nothing drawn ahead yet
            self._fill(self._buf)
        else:
            self._buf, self._spare = self._future.result(), self._buf
        self._future = _prefetcher().submit(self._fill, self._spare)

    def next(self, streams) -> np.ndarray:
        """(len(streams), *shape) draws for one tick of the given stream indices.

        Every stream advances, also those not asked for: a caller asks for a subset only
        when the others are finished (a dead robot), so their draws are never needed again.
        """
        if self._i >= self.block:
            self._next_block()
            self._i = 0
        i = self._i
        self._i += 1
        if streams == self._all:
            return self._buf[:, i]
        return self._buf[streams, i]
