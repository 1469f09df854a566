"""Vectorised 2-D ray casting against line segments and circles (numpy, no pymunk queries).

The camera and the IR sensors of all robots are cast in ONE batch per tick, all rays of a
robot starting at its centre (IR sensors look radially, so the distance from the rim is
the distance from the centre minus the radius). Each numpy call costs microseconds of
overhead whatever the array size, so few big calls beat many small ones; pymunk's
per-ray segment queries would be far slower.
"""
from __future__ import annotations

import numpy as np

# Hits closer than this are the ray's own origin.
_EPS = 1e-9


class SegmentSet:
    """Static segments a + s*e, s in [0, 1], each with an rgb colour (float, already shaded)."""

    def __init__(self, starts, ends, colours):
        starts = np.asarray(starts, dtype=float).reshape(-1, 2)
        ends = np.asarray(ends, dtype=float).reshape(-1, 2)
        self.ax, self.ay = starts[:, 0].copy(), starts[:, 1].copy()
        self.ex, self.ey = (ends - starts)[:, 0].copy(), (ends - starts)[:, 1].copy()
        self.colours = np.asarray(colours, dtype=float).reshape(-1, 3)

    def __len__(self):
        return len(self.ax)


def cast(ox, oy, dx, dy, segments: SegmentSet, cx, cy, cr):
    """Nearest hits of rays from a few origins.

    ox, oy: (O,) origins; dx, dy: (O, K) unit directions, K rays per origin; circles (C,).
    Returns (t, index), both (O, K): distance along the ray (inf if nothing is hit) and the
    hit object: 0..len(segments)-1 a segment, len(segments)+j circle j, -1 nothing.
    A circle containing the origin is not hit (a robot does not see itself).
    """
    o_x = ox[:, None, None]
    o_y = oy[:, None, None]
    d_x = dx[:, :, None]
    d_y = dy[:, :, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        # Ray/segment: o + t d = a + s e  ->  t = (w x e)/(d x e), s = (w x d)/(d x e), w = a - o.
        wx = segments.ax - o_x                      # (O, 1, M): per origin, not per ray
        wy = segments.ay - o_y
        wxe = wx * segments.ey - wy * segments.ex
        inv = 1.0 / (d_x * segments.ey - d_y * segments.ex)
        t_seg = wxe * inv
        s = (wx * d_y - wy * d_x) * inv
        t_seg = np.where((t_seg > _EPS) & (s >= 0.0) & (s <= 1.0), t_seg, np.inf)
        # Ray/circle: |o + t d - c|^2 = r^2, entry point t = -b - sqrt(b^2 - (|f|^2 - r^2)).
        fx = o_x - cx
        fy = o_y - cy
        c = fx * fx + fy * fy - cr * cr           # (O, 1, C); < 0: origin inside
        b = fx * d_x + fy * d_y
        t_circ = -b - np.sqrt(b * b - c)
        t_circ = np.where(t_circ > _EPS, t_circ, np.inf)  # NaN (miss) and behind/inside -> inf
        t_all = np.concatenate((t_seg, t_circ), axis=2)
    index = t_all.argmin(axis=2)
    t = t_all.reshape(-1, t_all.shape[2])[np.arange(index.size), index.ravel()].reshape(index.shape)
    index[t == np.inf] = -1
    return t, index
