"""Vectorised 2-D ray casting against line segments and circles (numpy, no pymunk queries).

The camera and the IR sensors of all robots are cast in ONE batch per tick, all rays of a
robot starting at its centre (IR sensors look radially, so the distance from the rim is
the distance from the centre minus the radius). Layout: objects x rays, rays on the last
(contiguous) axis: numpy broadcasting is several times faster with a long inner axis than
with the ~10 objects there, and few large calls beat many small ones.
"""
from __future__ import annotations

import numpy as np


class SegmentSet:
    """Static segments a + s*e, s in [0, 1], stored as (M, 1) columns for broadcasting."""

    def __init__(self, starts, ends):
        starts = np.asarray(starts, dtype=float).reshape(-1, 2)
        ends = np.asarray(ends, dtype=float).reshape(-1, 2)
        e = ends - starts
        self.ax, self.ay = starts[:, 0:1].copy(), starts[:, 1:2].copy()
        self.ex, self.ey = e[:, 0:1].copy(), e[:, 1:2].copy()

    def __len__(self):
        return len(self.ax)


def cast(ox, oy, dx, dy, segments: SegmentSet, cx, cy, cr):
    """Nearest hit of each ray (origin o, unit direction d; all (R,)) on segments or circles.

    Circles cx, cy, cr: (C,). Returns (t, hit, s), each (R,): the distance along the ray
    (inf if nothing is hit); the hit object (segment j, or len(segments) + j for circle j,
    -1 for nothing); and the segment parameter s in [0, 1] of the hit point (undefined for
    circles and misses). A circle containing the origin is not hit (no self-view).
    """
    ax, ay, ex, ey = segments.ax, segments.ay, segments.ex, segments.ey
    with np.errstate(divide="ignore", invalid="ignore"):
        # Ray/segment: o + t d = a + s e  ->  t = (w x e)/(d x e), s = (w x d)/(d x e), w = a - o.
        wx = ax - ox                               # (M, R)
        wy = ay - oy
        inv = 1.0 / (dx * ey - dy * ex)
        t_seg = (wx * ey - wy * ex) * inv
        s = (wx * dy - wy * dx) * inv
        # Parallel rays give inf/NaN and fail the tests; t > 0: in front of the origin.
        t_seg[~((t_seg > 0.0) & (np.abs(s - 0.5) <= 0.5))] = np.inf
        if len(cr):
            # Ray/circle: |o + t d - c|^2 = r^2, entry point t = -b - sqrt(b^2 - (|f|^2 - r^2)).
            fx = ox - cx[:, None]                   # (C, R)
            fy = oy - cy[:, None]
            b = fx * dx + fy * dy
            t_circ = -b - np.sqrt(b * b - (fx * fx + fy * fy - (cr * cr)[:, None]))
            t_circ[~(t_circ > 0.0)] = np.inf        # NaN (miss), behind or inside -> inf
            t_all = np.concatenate((t_seg, t_circ), axis=0)
        else:
            t_all = t_seg
    hit = t_all.argmin(axis=0)
    rays = np.arange(hit.size)
    t = t_all[hit, rays]
    s_hit = s[np.minimum(hit, len(ax) - 1), rays]
    hit[t == np.inf] = -1
    return t, hit, s_hit
