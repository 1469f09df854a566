"""Vectorised 2-D ray casting against line segments and circles (numpy, no pymunk queries).

The camera and the IR sensors of all robots are cast in ONE batch per tick, all rays of a
robot starting at its centre (IR sensors look radially, so the distance from the rim is
the distance from the centre minus the radius). Layout: objects x origins x rays, rays on
the last (contiguous) axis: numpy broadcasting is several times faster with a long inner
axis, terms that depend only on the origin are computed on the small (objects x origins)
arrays, and few large calls beat many small ones.
"""
from __future__ import annotations

import numpy as np


class SegmentSet:
    """Static segments a + s*e, s in [0, 1], stored as (M, 1, 1) for broadcasting."""

    def __init__(self, starts, ends):
        starts = np.asarray(starts, dtype=float).reshape(-1, 2)
        ends = np.asarray(ends, dtype=float).reshape(-1, 2)
        e = ends - starts
        self.ax, self.ay = starts[:, 0].reshape(-1, 1, 1), starts[:, 1].reshape(-1, 1, 1)
        self.ex, self.ey = e[:, 0].reshape(-1, 1, 1), e[:, 1].reshape(-1, 1, 1)

    def __len__(self):
        return len(self.ax)


def cast(ox, oy, dx, dy, segments: SegmentSet, cx, cy, cr):
    """Nearest hits of K rays from each of O origins on segments or circles.

    ox, oy: (O,) origins; dx, dy: (O, K) unit directions; circles cx, cy, cr: (C,).
    Returns (t, hit, s), each (O, K): the distance along the ray (inf if nothing is hit);
    the hit object (segment j, or len(segments) + j for circle j, -1 for nothing); and the
    segment parameter s in [0, 1] of the hit point (meaningless for circles and misses).
    A circle containing the origin is not hit (a robot does not see itself).
    """
    o_x = ox[:, None]
    o_y = oy[:, None]
    ax, ay, ex, ey = segments.ax, segments.ay, segments.ex, segments.ey
    with np.errstate(divide="ignore", invalid="ignore"):
        # Ray/segment: o + t d = a + s e  ->  t = (w x e)/(d x e), s = (w x d)/(d x e), w = a - o.
        wx = ax - o_x                              # (M, O, 1): per origin, not per ray
        wy = ay - o_y
        wxe = wx * ey - wy * ex
        inv = 1.0 / (dx * ey - dy * ex)            # (M, O, K)
        t_seg = wxe * inv
        s = (wx * dy - wy * dx) * inv
        # Parallel rays give inf/NaN and fail the tests; t > 0: in front of the origin.
        t_seg[~((t_seg > 0.0) & (np.abs(s - 0.5) <= 0.5))] = np.inf
        if len(cr):
            # Ray/circle: |o + t d - c|^2 = r^2, entry point t = -b - sqrt(b^2 - (|f|^2 - r^2)).
            fx = o_x - cx[:, None, None]            # (C, O, 1)
            fy = o_y - cy[:, None, None]
            c = fx * fx + fy * fy - (cr * cr)[:, None, None]
            b = fx * dx + fy * dy                   # (C, O, K)
            t_circ = -b - np.sqrt(b * b - c)
            t_circ[~(t_circ > 0.0)] = np.inf        # NaN (miss), behind or inside -> inf
            t_all = np.concatenate((t_seg, t_circ), axis=0)
        else:
            t_all = t_seg
    n_obj = t_all.shape[0]
    flat = t_all.reshape(n_obj, -1)
    hit = flat.argmin(axis=0)
    rays = np.arange(hit.size)
    t = flat[hit, rays]
    s_hit = s.reshape(len(ax), -1)[np.minimum(hit, len(ax) - 1), rays]
    hit[t == np.inf] = -1
    return t.reshape(dx.shape), hit.reshape(dx.shape), s_hit.reshape(dx.shape)
