"""1-D colour camera: one ray per pixel column, coloured by what the ray hits first.

Column i looks along bearing +fov/2 - (i + 0.5) * fov/N relative to the heading, so column
0 is the leftmost (largest bearing). The image is H=1 x W x 3 uint8 (rgb8).
"""
from __future__ import annotations

import math

import numpy as np


class CameraModel:
    """Pixel bearings of the camera (the pixels are rendered by raycast.pixels)."""

    def __init__(self, cfg: dict):
        self.pixels = cfg["pixels"]
        self.fov = math.radians(cfg["fov_deg"])
        self.noise_sd = cfg["noise_sd"]
        i = np.arange(self.pixels)
        self.bearings = self.fov / 2.0 - (i + 0.5) * self.fov / self.pixels

    def column_of(self, bearing: float):
        """The pixel column that looks along `bearing` [rad] (None if outside the view)."""
        col = math.floor((self.fov / 2.0 - bearing) / (self.fov / self.pixels))
        return col if 0 <= col < self.pixels else None
