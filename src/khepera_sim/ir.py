"""IR proximity sensors: geometry of the six front sensors and the response curve.

Curve and its source are in khepera_sim/defaults/khepera.yaml (`ir`): value(d) = A exp(-(d - d0)/s),
clipped to [0, max_value], proportional Gaussian noise; nothing within max_range reads 0.
The range published on ROS is the distance recovered by inverting the curve on the NOISY
value, so controllers see sensor noise in metres.
"""
from __future__ import annotations

import math

import numpy as np


class IRModel:
    """The response curve of one Khepera IR sensor and its inverse (vectorised)."""

    def __init__(self, cfg: dict):
        self.angles = np.radians(np.asarray(cfg["angles_deg"], dtype=float))
        self.max_range = cfg["max_range"]
        self.amplitude = cfg["amplitude"]
        self.offset = cfg["offset"]
        self.scale = cfg["scale"]
        self.max_value = cfg["max_value"]
        self.noise_sd = cfg["noise_sd"]
        # Saturation distance: closer than this every reading is max_value (the ADC clips).
        self.min_range = self.offset - self.scale * math.log(self.max_value / self.amplitude)
        # value = exp(k_value - d / scale), distance = k_range - scale * log(value) (the
        # compiled sensing pass in raycast uses these).
        self.k_value = math.log(self.amplitude) + self.offset / self.scale
        self.k_range = self.offset + self.scale * math.log(self.amplitude)

    def value(self, distance):
        """Noise-free reading for true distances [m] (inf/beyond max_range -> 0)."""
        distance = np.asarray(distance, dtype=float)
        # exp(-inf) = 0 for "nothing hit"; negative distances cannot occur (rim origin).
        v = np.minimum(self.amplitude * np.exp((self.offset - distance) / self.scale), self.max_value)
        return v * (distance <= self.max_range)

    def noisy_value(self, distance, std_normal):
        """Reading with proportional noise; `std_normal` are N(0,1) draws of the same shape."""
        v = self.value(distance) * (1.0 + self.noise_sd * std_normal)
        return np.minimum(np.maximum(v, 0.0), self.max_value)

    def distance(self, value):
        """Invert the curve: reading -> distance [m], clipped to [min_range, max_range]; 0 -> inf."""
        value = np.asarray(value, dtype=float)
        d = self.offset - self.scale * np.log(np.maximum(value, 1e-300) / self.amplitude)
        d = np.minimum(np.maximum(d, self.min_range), self.max_range)
        return np.where(value > 0.0, d, np.inf)
