"""1-D colour camera: one ray per pixel column, coloured by what the ray hits first.

Column i looks along bearing +fov/2 - (i + 0.5) * fov/N relative to the heading, so column
0 is the leftmost (largest bearing). The image is H=1 x W x 3 uint8 (rgb8).
"""
from __future__ import annotations

import math

import numpy as np


class CameraModel:
    """Pixel bearings and the conversion of hit colours into a noisy rgb8 row."""

    def __init__(self, cfg: dict):
        self.pixels = cfg["pixels"]
        self.fov = math.radians(cfg["fov_deg"])
        self.noise_sd = cfg["noise_sd"]
        i = np.arange(self.pixels)
        self.bearings = self.fov / 2.0 - (i + 0.5) * self.fov / self.pixels
        from . import raycast  # numba: only for processes that build a World (see ir.py)
        self._kernels = raycast

    def column_of(self, bearing: float):
        """The pixel column that looks along `bearing` [rad] (None if outside the view)."""
        col = math.floor((self.fov / 2.0 - bearing) / (self.fov / self.pixels))
        return col if 0 <= col < self.pixels else None

    def images(self, hit, s, seg_colours, seg_bounds, circle_colours, std_normal):
        """Noisy uint8 images (n, 1, W, 3) from the first W rays' hits (raycast.cast).

        Colour per hit object: segment j -> seg_colours[j, 0 | 1 | 2] (plain | s < lo | s > hi,
        (lo, hi) = seg_bounds[j]); circle c -> circle_colours[c]; nothing -> black. Pixel =
        clip(rint(colour + noise_sd * N(0,1)), 0, 255) with std_normal (n, W, 3).
        """
        images = np.empty((hit.shape[0], 1, self.pixels, 3), dtype=np.uint8)
        self._kernels.pixels(hit, s, self.pixels, seg_colours, seg_bounds, circle_colours, std_normal,
                             self.noise_sd, images)
        return images
