"""Compiled (numba) kernels for one tick of sensing: ray casting, camera pixels, IR curve.

All rays of a robot start at its centre (IR sensors look radially, so the distance from
the rim is the distance from the centre minus the radius). Per robot: the camera's pixel
rays, then the IR rays. Each ray is tested against every static segment (wall faces,
obstacle edges) and every circle (the feeder, the live robots) in a plain loop; the
nearest hit wins, ties going to the first object in that order.

Why numba: a tick is 64 ms simulated and the target is >= 1000x real time, so sensing two
robots (252 rays x 15 objects, 240 noisy pixels, 12 IR readings) has a budget of a few
tens of microseconds; numpy spends that on the overhead of its ~40 calls alone. The
kernels are compiled once per machine (`cache=True`, eagerly from explicit signatures)
and loaded from the cache by every later process. Where numba finds no writable cache
directory (a read-only install and an unwritable home; NUMBA_CACHE_DIR chooses one), they
are compiled in memory, once per process, with a warning (`_njit`).

Bit-identity with the former numpy implementation is deliberate: every float expression
is written in the same order as before (no fused multiply-add, no fastmath), cos/sin are
the C library's as numpy's are, and the IR curve's exp and log are left to numpy
(`world.World.sense`) because numpy's SIMD exp/log differ from the C library's in the last
bit for some inputs.

Ray/segment: o + t d = a + s e  ->  t = (w x e)/(d x e), s = (w x d)/(d x e), w = a - o;
a hit needs t > 0 and s in [0, 1]. Ray/circle: |o + t d - c|^2 = r^2, entry point
t = -b - sqrt(b^2 - (|f|^2 - r^2)), f = o - c, b = f.d; a hit needs t > 0, so a circle that
contains the origin (a robot's own body) is never hit.
"""
from __future__ import annotations

import math
import warnings

import numpy as np
from numba import njit as _numba_njit

# Object index of "nothing hit".
MISS = -1

_CAST_SIG = ("void(float64[:, ::1], float64[::1], int64, float64[:, ::1], float64[::1], float64,"
             " float64[:, ::1], int64[:, ::1], float64[:, ::1])")
# error_model="numpy": x/0 gives inf/NaN as in numpy (a ray parallel to a segment), not an
# exception; it also lets LLVM vectorise the inner loops over rays.
_JIT = dict(cache=True, nogil=True, error_model="numpy")


_IN_MEMORY: list = []     # kernels compiled without the cache


def njit(signature, cache=True, **options):
    """numba's njit(signature, cache=cache, **options), falling back to an in-memory compile
    where no cache directory is writable (numba raises RuntimeError for cache=True then)."""
    def decorate(func):
        if cache:
            try:
                return _numba_njit(signature, cache=True, **options)(func)
            except RuntimeError as err:
                if not _IN_MEMORY:            # one warning for all the kernels
                    warnings.warn(f"numba cannot cache the sensing kernels ({err}); compiling them in memory "
                                  "(set NUMBA_CACHE_DIR to a writable directory to compile once)", RuntimeWarning,
                                  stacklevel=2)
                _IN_MEMORY.append(func.__name__)
        return _numba_njit(signature, cache=False, **options)(func)
    return decorate


# [rad] the camera's view, widened by this on either side, is the wedge an object must
# reach into to be tested against the camera rays (`cast`): far more than any rounding of
# the ray directions or of the cross products that test it (~1e-16 relative).
CONE_MARGIN = 1e-6


@njit(_CAST_SIG, **_JIT)
def cast(poses, bearings, n_cone, segments, feeder, radius, t_out, hit_out, s_out):
    """Nearest hits of the rays `bearings` (K,) from each robot pose (n, 3) = (x, y, yaw).

    segments (M, 4): rows (ax, ay, ex, ey) for a + s e, s in [0, 1]. Circles: the feeder
    (x, y, r) and every robot of `poses` with `radius`. Writes (n, K) arrays: t_out the
    distance along the ray (inf: nothing hit); hit_out the object (segment j, M for the
    feeder, M + 1 + i for robot i, MISS for nothing); s_out the segment parameter of the
    hit point (meaningless for circles and misses).

    The first `n_cone` rays (the camera's) span a wedge of less than pi (else, or with
    n_cone 0, nothing is culled): an object wholly outside one of its two edges, widened by
    CONE_MARGIN, cannot be hit by any of them, so those rays skip it - the same results as
    testing it (every test of such a ray would fail), bit for bit. A robot's own disc
    contains its origin and is never hit (t < 0), so it is not tested.
    """
    n = poses.shape[0]
    n_rays = bearings.shape[0]
    m = segments.shape[0]
    dx = np.empty(n_rays)
    dy = np.empty(n_rays)
    lo_b = np.inf
    hi_b = -np.inf
    for k in range(n_cone):
        lo_b = min(lo_b, bearings[k])
        hi_b = max(hi_b, bearings[k])
    cull = n_cone > 0 and hi_b - lo_b + 2.0 * CONE_MARGIN < math.pi
    for o in range(n):
        ox = poses[o, 0]
        oy = poses[o, 1]
        yaw = poses[o, 2]
        best = t_out[o]
        best_j = hit_out[o]
        best_s = s_out[o]
        for k in range(n_rays):
            a = yaw + bearings[k]
            dx[k] = math.cos(a)
            dy[k] = math.sin(a)
            best[k] = np.inf
            best_j[k] = MISS
            best_s[k] = np.nan
        # The wedge's edges: left (lx, ly), right (rx, ry); inside is right of the left edge
        # (cross < 0) and left of the right edge (cross > 0).
        lx = math.cos(yaw + hi_b + CONE_MARGIN)
        ly = math.sin(yaw + hi_b + CONE_MARGIN)
        rx = math.cos(yaw + lo_b - CONE_MARGIN)
        ry = math.sin(yaw + lo_b - CONE_MARGIN)
        # Object by object, all rays in the inner loop (branch-free: it vectorises).
        for j in range(m):
            wx = segments[j, 0] - ox
            wy = segments[j, 1] - oy
            ex = segments[j, 2]
            ey = segments[j, 3]
            wxe = wx * ey - wy * ex
            bx = wx + ex                        # the segment's ends: (wx, wy), (bx, by)
            by = wy + ey
            # The camera's rays, unless culled, then the rest (two loops with fixed bounds
            # vectorise better than one from a variable start).
            seen = not (cull and ((lx * wy - ly * wx > 0.0 and lx * by - ly * bx > 0.0)
                                  or (rx * wy - ry * wx < 0.0 and rx * by - ry * bx < 0.0)))
            for part in range(2):
                if part == 0 and not seen:
                    continue
                lo, hi = (0, n_cone) if part == 0 else (n_cone, n_rays)
                for k in range(lo, hi):
                    inv = 1.0 / (dx[k] * ey - dy[k] * ex)
                    t = wxe * inv
                    s = (wx * dy[k] - wy * dx[k]) * inv
                    # NaN/inf from parallel rays fail these comparisons.
                    ok = (t > 0.0) & (abs(s - 0.5) <= 0.5) & (t < best[k])
                    best[k] = t if ok else best[k]
                    best_j[k] = j if ok else best_j[k]
                    best_s[k] = s if ok else best_s[k]
        for c in range(n + 1):
            if c == 0:
                fx = ox - feeder[0]
                fy = oy - feeder[1]
                r = feeder[2]
            elif c == o + 1:
                continue                        # its own disc
            else:
                fx = ox - poses[c - 1, 0]
                fy = oy - poses[c - 1, 1]
                r = radius
            cc = fx * fx + fy * fy - r * r
            # The centre is at (-fx, -fy) from the origin: the disc is outside an edge if its
            # centre is farther than r beyond it (the edges are unit vectors).
            reach = r * (1.0 + 1e-9) + 1e-12
            seen = not (cull and (ly * fx - lx * fy > reach or ry * fx - rx * fy < -reach))
            for part in range(2):
                if part == 0 and not seen:
                    continue
                lo, hi = (0, n_cone) if part == 0 else (n_cone, n_rays)
                for k in range(lo, hi):
                    b = fx * dx[k] + fy * dy[k]
                    t = -b - math.sqrt(b * b - cc)  # NaN: the line misses the circle
                    ok = (t > 0.0) & (t < best[k])
                    best[k] = t if ok else best[k]
                    best_j[k] = m + c if ok else best_j[k]


@njit("void(int64[:, ::1], float64[:, ::1], int64, float64[:, :, ::1], float64[:, ::1], float64[:, ::1],"
      " float64[:, :], int64, float64, uint8[:, :, :, ::1])", **_JIT)
def pixels(hit, s, n_px, seg_colours, seg_bounds, circle_colours, noise, first, noise_sd, images):
    """Noisy rgb8 images (n, 1, n_px, 3) from the first n_px rays' hits (see `cast`).

    seg_colours (M, 3, 3): per segment its plain colour, the colour for s < lo and the
    colour for s > hi, with seg_bounds (M, 2) = (lo, hi); circle_colours (C, 3); a miss is
    black. Pixel = clip(rint(colour + noise_sd * N), 0, 255), N = noise[o, first + 3 k + ch]
    (N(0,1) draws: per robot row, the pixels' r, g, b from column `first` on).
    """
    m = seg_colours.shape[0]
    for o in range(hit.shape[0]):
        for k in range(n_px):
            j = hit[o, k]
            for ch in range(3):
                if j == MISS:
                    col = 0.0
                elif j < m:
                    sk = s[o, k]
                    if sk < seg_bounds[j, 0]:
                        col = seg_colours[j, 1, ch]
                    elif sk > seg_bounds[j, 1]:
                        col = seg_colours[j, 2, ch]
                    else:
                        col = seg_colours[j, 0, ch]
                else:
                    col = circle_colours[j - m, ch]
                px = np.rint(col + noise_sd * noise[o, first + 3 * k + ch])
                images[o, 0, k, ch] = min(max(px, 0.0), 255.0)


# The IR curve value(d) = min(exp(k_value - d/scale), max_value) and its inverse
# range(v) = k_range - scale * log(v) in three passes around numpy's exp and log.

@njit("void(float64[:, ::1], int64, float64, float64, float64, float64[:, ::1], float64[:, ::1])",
      **_JIT)
def ir_exponent(t, first, radius, k_value, scale, distance, exponent):
    """distance (n, S) = t[:, first:] - radius (rim to hit); exponent = k_value - distance/scale."""
    for o in range(distance.shape[0]):
        for j in range(distance.shape[1]):
            d = t[o, first + j] - radius
            distance[o, j] = d
            exponent[o, j] = k_value - d / scale


@njit("void(float64[:, ::1], float64[:, ::1], float64[:, :], float64, float64, float64,"
      " float64[:, ::1], float64[:, ::1])", **_JIT)
def ir_noisy(distance, expd, noise, max_range, max_value, noise_sd, value, log_arg):
    """value = clip(min(expd, max_value) * [distance <= max_range] * (1 + noise_sd noise), 0,
    max_value); log_arg = max(value, 1e-300) (the argument of the range's log). `noise` may
    have more columns than `value` (the pixel draws after the IR ones)."""
    for o in range(value.shape[0]):
        for j in range(value.shape[1]):
            v = min(expd[o, j], max_value)
            v = v * (1.0 if distance[o, j] <= max_range else 0.0)
            v = v * (1.0 + noise_sd * noise[o, j])
            v = min(max(v, 0.0), max_value)
            value[o, j] = v
            log_arg[o, j] = max(v, 1e-300)


@njit("void(float64[:, ::1], float64[:, ::1], float64, float64, float64, float64, float64[:, ::1])",
      **_JIT)
def ir_range(value, log_v, k_range, scale, min_range, max_range, out):
    """out = clip(k_range - scale * log_v, min_range, max_range), inf where value is 0."""
    for o in range(out.shape[0]):
        for j in range(out.shape[1]):
            if value[o, j] <= 0.0:
                out[o, j] = np.inf
            else:
                out[o, j] = min(max(k_range - scale * log_v[o, j], min_range), max_range)


# One tick of sensing in three compiled calls (each call costs a microsecond of dispatch
# plus a fraction per argument, which is what matters at this size): rays, IR exponent and
# noisy pixels; numpy's exp; noisy IR values; numpy's log; IR ranges (`world.World.sense`).
# The IR constants travel in one array, IR_CONSTANTS its layout; the IR arrays of a tick in
# one (3, n, S) array `ir` (true distance, noisy value, range) and one scratch `work`.
# `noise` (n, S + 3 * n_px): per robot its S IR draws, then its pixel draws (r, g, b per pixel).

IR_CONSTANTS = ("k_value", "scale", "max_range", "max_value", "noise_sd", "k_range", "min_range")
_K_VALUE, _SCALE, _MAX_RANGE, _MAX_VALUE, _NOISE_SD, _K_RANGE, _MIN_RANGE = range(len(IR_CONSTANTS))


@njit("void(float64[:, ::1], float64[::1], float64[:, ::1], float64[::1], float64, float64[:, :, ::1],"
      " float64[:, ::1], float64[:, ::1], float64[:, :], float64, float64[::1], float64[:, ::1],"
      " int64[:, ::1], float64[:, ::1], uint8[:, :, :, ::1], float64[:, :, ::1], float64[:, ::1])", **_JIT)
def sense_rays(poses, bearings, segments, feeder, radius, seg_colours, seg_bounds, circle_colours, noise,
               cam_noise_sd, ir_constants, t, hit, s, images, ir, work):
    """`cast` of every ray, the noisy pixels of the first n_px (`pixels`) and the IR exponent
    of the rest (`ir_exponent`, distance into ir[0], exponent into work)."""
    n_ir = ir.shape[2]
    n_px = bearings.shape[0] - n_ir
    cast(poses, bearings, n_px, segments, feeder, radius, t, hit, s)
    ir_exponent(t, n_px, radius, ir_constants[_K_VALUE], ir_constants[_SCALE], ir[0], work)
    pixels(hit, s, n_px, seg_colours, seg_bounds, circle_colours, noise, n_ir, cam_noise_sd, images)


@njit("void(float64[:, :, ::1], float64[:, ::1], float64[:, :], float64[::1])", **_JIT)
def sense_ir_values(ir, work, noise, ir_constants):
    """`ir_noisy` on work = exp(exponent): noisy values into ir[1], the log's argument into work."""
    ir_noisy(ir[0], work, noise, ir_constants[_MAX_RANGE], ir_constants[_MAX_VALUE], ir_constants[_NOISE_SD],
             ir[1], work)


@njit("void(float64[:, :, ::1], float64[:, ::1], float64[::1])", **_JIT)
def sense_ir_ranges(ir, log_v, ir_constants):
    """`ir_range` on log_v = log(value): ranges into ir[2]."""
    ir_range(ir[1], log_v, ir_constants[_K_RANGE], ir_constants[_SCALE], ir_constants[_MIN_RANGE],
             ir_constants[_MAX_RANGE], ir[2])
