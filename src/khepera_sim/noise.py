"""Seeded Gaussian noise, drawn in blocks (one numpy call per block, not per tick)."""
from __future__ import annotations

import numpy as np


class NoiseStream:
    """Standard-normal draws of a fixed shape per tick from one seeded generator.

    Draws come in blocks of `block` ticks: the sequence is identical to drawing tick by
    tick from the same generator stream, so results depend only on the seed.
    """

    def __init__(self, rng: np.random.Generator, shape, block: int = 256):
        self.rng, self.shape, self.block = rng, tuple(shape), block
        self._buf = None
        self._i = block

    def next(self) -> np.ndarray:
        """N(0,1) draws of `shape` for one tick."""
        if self._i >= self.block:
            self._buf = self.rng.standard_normal((self.block,) + self.shape)
            self._i = 0
        out = self._buf[self._i]
        self._i += 1
        return out
