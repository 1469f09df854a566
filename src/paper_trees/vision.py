"""Colour vision for the 1-D camera: pixel bearings, colour classes, runs and object finders.

Pure numpy. The camera image is a row of rgb8 pixels (H=1 x W x 3); column i looks along
bearing b_i = +fov/2 - (i + 0.5) * fov/W relative to the heading (REP-103: counter-clockwise
positive, radians). The simulator shades every surface by a brightness factor (per wall, per
obstacle face) and adds Gaussian pixel noise, so a colour is recognised by its *direction*
in rgb space (chromaticity) plus a plausible brightness range, never by exact values.

Everything the classifier knows comes from the world description (the parsed
khepera_sim/defaults/world.yaml dict): landmark colours, feeder full/empty, robots, wall and obstacles.
Nothing assumes the default world.

Continuous column coordinate: u in [0, W), pixel i covers [i, i+1), its centre u = i + 0.5.
Edges between runs are given in u (sub-pixel where a boundary pixel is a colour mixture).
"""
from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

# Khepera I body radius (khepera_sim/defaults/khepera.yaml body.diameter = 0.055): the default size of
# another robot when its distance is estimated from its angular width.
DEFAULT_ROBOT_RADIUS = 0.0275
DEFAULT_NOISE_SD = 3.0

WALLS = ("north", "east", "south", "west")

UNKNOWN = "unknown"
WALL = "wall"
FEEDER_FULL = "feeder_full"
FEEDER_EMPTY = "feeder_empty"
OBSTACLE = "obstacle"


def landmark_label(name: str) -> str:
    """Class label of the landmark panel `name`."""
    return "landmark:" + name


def robot_label(name: str) -> str:
    """Class label of the robot `name`."""
    return "robot:" + name


# ---------------------------------------------------------------- camera geometry

def camera_params(camera, image=None):
    """(width, fov [rad], noise_sd) from a camera description.

    Accepts the `camera` section of khepera_sim/defaults/khepera.yaml ({"pixels", "fov_deg", "noise_sd"}),
    the whole khepera.yaml dict, a dict with "width"/"fov" (radians), a (width, fov) tuple,
    or an object with such attributes (e.g. khepera_sim.camera.CameraModel). If `image` is
    given its width wins (the image is what was actually seen).
    """
    if type(camera) is MappingProxyType:
        # A schema's read-only camera parameter, the same object every tick: read it once.
        known = _CAMERAS.get(id(camera))
        if known is None or known[0] is not camera:
            if len(_CAMERAS) > 32:
                _CAMERAS.clear()
            known = _CAMERAS[id(camera)] = (camera,) + _camera_fields(camera)   # holding it keeps its id
        width, fov, noise = known[1:]
    else:
        width, fov, noise = _camera_fields(camera)
    if image is not None:
        width = np.asarray(image).reshape(-1, 3).shape[0]
    if width is None or fov is None:
        raise ValueError(f"camera description needs a width and a field of view, got {camera!r}")
    return int(width), float(fov), float(noise)


_CAMERAS: dict = {}


def _camera_fields(camera):
    """(width or None, fov or None, noise_sd) of a camera description (see camera_params)."""
    width = fov = None
    noise = DEFAULT_NOISE_SD
    if isinstance(camera, Mapping):
        if "camera" in camera and isinstance(camera["camera"], Mapping):
            camera = camera["camera"]
        width = camera.get("pixels", camera.get("width"))
        if "fov_deg" in camera:
            fov = math.radians(camera["fov_deg"])
        else:
            fov = camera.get("fov")
        noise = camera.get("noise_sd", camera.get("noise_std", noise))
    elif isinstance(camera, (tuple, list)):
        width, fov = camera[0], camera[1]
        if len(camera) > 2:
            noise = camera[2]
    elif camera is not None:
        width = getattr(camera, "pixels", getattr(camera, "width", None))
        fov = getattr(camera, "fov", None)
        noise = getattr(camera, "noise_sd", noise)
    return width, fov, noise


def column_bearings(width: int, fov: float) -> np.ndarray:
    """Bearing [rad] of each pixel column's centre: +fov/2 - (i + 0.5) * fov/width."""
    i = np.arange(int(width))
    return fov / 2.0 - (i + 0.5) * fov / width


def bearing_of_u(u, width: int, fov: float):
    """Bearing [rad] of the continuous column coordinate u (u = i + 0.5 is pixel i's centre)."""
    if np.ndim(u):
        return fov / 2.0 - np.asarray(u, dtype=float) * fov / width
    return fov / 2.0 - float(u) * fov / width


# ---------------------------------------------------------------- the palette

class Palette:
    """The colour classes of one world and a vectorised pixel classifier.

    Each class is a base colour C with a set of admissible brightness factors k (the pixel
    is modelled as k * C + noise): the per-wall shading levels for the wall, a continuous
    range for the landmark panels (also per-wall shaded) and for shaded solids (feeder,
    obstacles, robots). A pixel p takes the class with the smallest residual
    |p - k* C| (k* = p.C / C.C, the best brightness) among the classes whose k* is
    admissible, if that residual is below a noise-derived threshold; else "unknown".
    """

    def __init__(self, world: dict, noise_sd: float = DEFAULT_NOISE_SD, extra_colours=None):
        self._memo: dict = {}
        arena = world["arena"]
        shading = arena.get("shading") or {w: 1.0 for w in WALLS}
        self.shading = {w: float(shading.get(w, 1.0)) for w in WALLS}
        levels = np.array(sorted(set(self.shading.values())))
        self.noise_sd = float(noise_sd)
        labels, colours, kmin, kmax, discrete, priority = [], [], [], [], [], []

        def add(label, colour, lo, hi, levels_=None, prio=0.0):
            labels.append(label)
            colours.append([float(c) for c in colour])
            kmin.append(lo)
            kmax.append(hi)
            discrete.append(levels_)
            priority.append(prio)

        # Wall grey: only at the discrete shading levels, so a grey obstacle face of another
        # brightness is not taken for a wall (and vice versa).
        add(WALL, arena["wall_colour"], levels.min() - 0.08, levels.max() + 0.08, levels)
        for lm in world.get("landmarks", []):
            add(landmark_label(lm["name"]), lm["colour"], levels.min() - 0.12, levels.max() + 0.12)
        feeder = world.get("feeder")
        if feeder:
            add(FEEDER_FULL, feeder["colour_full"], 0.3, 1.25)
            add(FEEDER_EMPTY, feeder["colour_empty"], 0.3, 1.25)
        for rb in world.get("robots", []):
            if "colour" in rb:
                add(robot_label(rb["name"]), rb["colour"], 0.3, 1.25)
        for name, col in (extra_colours or {}).items():
            add(name, col, 0.3, 1.25)
        # Obstacles last and with a small penalty: a grey box and the grey wall have the same
        # chromaticity, the wall wins where its shading level fits.
        for ob in world.get("obstacles", []):
            add(OBSTACLE, ob["colour"], 0.3, 1.25, None, 1e-6)

        self.labels = labels
        self.colours = np.array(colours, dtype=float).reshape(-1, 3)
        self.cc = np.maximum((self.colours ** 2).sum(axis=1), 1e-9)
        self.kmin = np.array(kmin)
        self.kmax = np.array(kmax)
        self.priority = np.array(priority)
        # Discrete levels as a padded (K, L) array; continuous classes have none.
        nl = max(len(levels), 1)
        self.levels = np.full((len(labels), nl), np.nan)
        for j, lv in enumerate(discrete):
            if lv is not None:
                self.levels[j, : len(lv)] = lv
        self.is_discrete = np.array([lv is not None for lv in discrete])
        # For _classify: the discrete classes' columns and their levels with the padding as
        # +inf (|k - inf| = inf never wins a min, as nanmin skips the NaN padding).
        self._disc = np.flatnonzero(self.is_discrete)
        self._disc_levels = np.ascontiguousarray(np.where(np.isnan(self.levels), np.inf, self.levels)[self._disc])
        # Half-width of a discrete level window in k: 4.5 noise sigmas of k* (k* noise is
        # noise_sd / |C|), at least 0.03 and at most half the closest level gap.
        norm = np.sqrt(self.cc)
        gap = np.min(np.diff(levels)) if len(levels) > 1 else 1.0
        self.level_tol = np.clip(4.5 * self.noise_sd / norm, 0.03, max(gap / 2.0, 0.03))
        self._disc_tol = self.level_tol[self._disc]
        self._thr0 = 4.0 * self.noise_sd * 1.4143
        self.index = {lab: j for j, lab in enumerate(labels)}
        # For the finders that read the run table: feeder classes (-> full?), landmark names.
        self.feeder_classes = {j: lab == FEEDER_FULL for j, lab in enumerate(labels)
                               if lab in (FEEDER_FULL, FEEDER_EMPTY)}
        self.landmark_names = {j: lab[len("landmark:"):] for j, lab in enumerate(labels)
                               if lab.startswith("landmark:")}

    def classify(self, image):
        """Per-pixel class index (-1 = unknown) and brightness factor k* of that class.

        Returns (cls (W,) int, k (W,) float, K (W, n_classes) all k*, pixels (W, 3) float),
        read-only. Several senses look at the same image each tick (feeder, landmarks,
        position), so the last few results are memoised by the image's bytes.
        """
        key = np.ascontiguousarray(image, dtype=np.uint8).tobytes() if np.asarray(image).dtype == np.uint8 else None
        if key is not None:
            hit = self._memo.get(key)
            if hit is not None:
                return hit
        result = self._classify(image)
        for a in result:
            a.setflags(write=False)
        if key is not None:
            if len(self._memo) >= 4:
                self._memo.pop(next(iter(self._memo)))
            self._memo[key] = result
        return result

    def _classify(self, image):
        image = np.asarray(image)
        kernel = _classify_kernel() if image.dtype == np.uint8 and image.size % 3 == 0 else None
        if kernel is not None:
            # The same arithmetic per pixel and class, the pixels' conversion and products
            # included, compiled (one call instead of ~25); for rgb8 images (finite pixels:
            # no NaN to order in the argmin).
            rgb = _read_only(np.ascontiguousarray(image.reshape(-1, 3)))
            n = len(rgb)
            p = np.empty((n, 3))
            k = np.empty((n, len(self.colours)))
            cls = np.empty(n, dtype=np.int64)
            kk = np.empty(n)
            kernel(rgb, self.colours, self.cc, self.kmin, self.kmax, self.priority, self._disc,
                   self._disc_levels, self._disc_tol, self._thr0, p, k, cls, kk)
            return cls, kk, k, p
        p = np.asarray(image, dtype=float).reshape(-1, 3)
        dot = p @ self.colours.T                      # (W, K)
        pp = np.add.reduce(p * p, axis=1)              # = .sum(axis=1), minus the wrapper
        return self._classify_numpy(p, dot, pp)

    def _classify_numpy(self, p, dot, pp):
        """:meth:`_classify` after the matrix product, in numpy (the kernel's reference)."""
        k = dot / self.cc
        pp = pp[:, None]
        # Orthogonal residual |p - k* C|^2 = |p|^2 - (p.C)^2 / |C|^2.
        r2 = np.maximum(pp - dot * k, 0.0)
        ok = (k >= self.kmin) & (k <= self.kmax)
        disc = self._disc
        if len(disc):
            # Discrete classes only: k* must lie near one of their levels.
            dk = np.abs(k[:, disc, None] - self._disc_levels[None, :, :])
            ok[:, disc] &= dk.min(axis=2) <= self._disc_tol
        # Threshold: noise of the 2-D orthogonal residual (sigma * sqrt(2)) times 4, plus 6%
        # of the brightness for renderer colour quirks (clipping at 255, mixed pixels).
        thr = self._thr0 + 0.06 * np.sqrt(pp)
        ok &= r2 <= thr * thr
        cost = np.where(ok, r2 + self.priority, np.inf)
        cls = np.argmin(cost, axis=1)
        w = np.arange(len(cls))
        kk = k[w, cls]
        cls = np.where(ok.any(axis=1), cls, -1)   # the minimum is finite iff any class fits
        return cls, kk, k, p


def _classify_loop(rgb, colours, cc, kmin, kmax, priority, disc, disc_levels, disc_tol, thr0, p_out, k_out,
                   cls_out, kk_out):
    """Palette._classify_numpy as one loop over pixels and classes (compiled by numba, see
    _classify_kernel), from the rgb8 pixels on: every float operation is the numpy code's,
    in its order - the pixels as floats, their products with the colours (BLAS, as numpy's
    matmul), |p|^2 summed left to right (numpy's reduce of 3 terms), a division, products,
    differences, a square root, comparisons, minima - so the result is bit-identical
    (test/test_stack_speedups.py)."""
    for i in range(rgb.shape[0]):
        for c in range(3):
            p_out[i, c] = float(rgb[i, c])
    dot = p_out @ colours.T
    pp = np.empty(rgb.shape[0])
    for i in range(rgb.shape[0]):
        pp[i] = p_out[i, 0] * p_out[i, 0] + p_out[i, 1] * p_out[i, 1] + p_out[i, 2] * p_out[i, 2]
    n, m = dot.shape
    nd = disc.shape[0]
    nl = disc_levels.shape[1]
    for i in range(n):
        thr = thr0 + 0.06 * np.sqrt(pp[i])
        thr2 = thr * thr
        best = -1
        best_cost = np.inf
        for j in range(m):
            kj = dot[i, j] / cc[j]
            k_out[i, j] = kj
        for j in range(m):
            kj = k_out[i, j]
            r2 = pp[i] - dot[i, j] * kj
            if not r2 >= 0.0:          # np.maximum(r2, 0.0), which keeps a NaN
                r2 = r2 if r2 != r2 else 0.0
            ok = kj >= kmin[j] and kj <= kmax[j]
            if ok:
                for d in range(nd):
                    if disc[d] == j:
                        near = np.inf
                        for lv in range(nl):
                            dk = abs(kj - disc_levels[d, lv])
                            if dk < near:
                                near = dk
                        ok = near <= disc_tol[d]
                        break
            if ok and r2 <= thr2:
                cost = r2 + priority[j]
                if best < 0 or cost < best_cost:      # argmin: the first of equal costs
                    best = j
                    best_cost = cost
        cls_out[i] = best
        kk_out[i] = k_out[i, best if best >= 0 else 0]


_KERNELS: dict = {}


def compiled(func, signature):
    """``func`` compiled by numba for ``signature`` (cached on disk, so compiled once per
    machine), made on the first call only: processes that never need it do not import
    numba (~0.6 s). None where numba is missing (callers then run their numpy code). Where
    no cache directory is writable it is compiled in memory, once per process, with a warning.

    ``signature``: a numba signature string, or ``signature(types)`` making one from
    ``numba.types`` (what a string cannot say, e.g. read-only arrays)."""
    if func not in _KERNELS:
        try:
            from numba import njit, types
        except ImportError:            # pragma: no cover - numba is a dependency
            _KERNELS[func] = None
        else:
            if callable(signature):
                signature = signature(types)
            options = dict(nogil=True, error_model="numpy")
            try:
                _KERNELS[func] = njit(signature, cache=True, **options)(func)
            except RuntimeError as err:      # no writable cache directory (a read-only install)
                warnings.warn(f"numba cannot cache {func.__name__} ({err}); compiling it in memory "
                              "(set NUMBA_CACHE_DIR to a writable directory to compile once)", RuntimeWarning,
                              stacklevel=2)
                _KERNELS[func] = njit(signature, cache=False, **options)(func)
    return _KERNELS[func]


def load_kernels() -> None:
    """Compile (or load from numba's disk cache) every kernel of this module now, not at
    the first image (Schema.warm_up of the schemas that read the camera)."""
    _classify_kernel()
    _run_table_kernel()


def _classify_kernel():
    """The compiled _classify_loop (see :func:`compiled`); the pixels are read-only."""
    def signature(types):
        f64, i64 = types.float64, types.int64
        c1, c2 = types.Array(f64, 1, "C"), types.Array(f64, 2, "C")
        return types.void(types.Array(types.uint8, 2, "C", readonly=True), c2, c1, c1, c1, c1,
                          types.Array(i64, 1, "C"), c2, c1, f64, c2, c2, types.Array(i64, 1, "C"), c1)
    return compiled(_classify_loop, signature)


_PALETTES: dict = {}


def _world_key(world: dict, noise_sd: float):
    # Cheap fingerprint of everything the palette depends on: a user may load another world
    # (moved landmarks, new colours) into the same process.
    return (repr(world.get("arena")), repr(world.get("landmarks")), repr(world.get("feeder")),
            repr(world.get("obstacles")), repr([r.get("colour") for r in world.get("robots", [])]),
            round(noise_sd, 3))


_BY_ID: dict = {}


def palette(world: dict, noise_sd: float = DEFAULT_NOISE_SD) -> Palette:
    """The (cached) Palette of `world`."""
    # A schema passes the same (read-only) world object every tick: skip the fingerprint.
    known = _BY_ID.get((id(world), noise_sd))
    if known is not None and known[0] is world:
        return known[1]
    key = _world_key(world, noise_sd)
    pal = _PALETTES.get(key)
    if pal is None:
        if len(_PALETTES) > 32:
            _PALETTES.clear()
        pal = _PALETTES[key] = Palette(world, noise_sd)
    if len(_BY_ID) > 32:
        _BY_ID.clear()
    _BY_ID[(id(world), noise_sd)] = (world, pal)  # holding `world` keeps its id unique
    return pal


def classify(image, world: dict, camera=None):
    """Class label of every pixel ("wall", "landmark:<name>", "feeder_full", "feeder_empty",
    "robot:<name>", "obstacle" or "unknown")."""
    noise = camera_params(camera, image)[2] if camera is not None else DEFAULT_NOISE_SD
    pal = palette(world, noise)
    cls = pal.classify(image)[0]
    return [pal.labels[c] if c >= 0 else UNKNOWN for c in cls]


# ---------------------------------------------------------------- runs and edges

def _mix_fraction(p, a, b):
    """Fraction t of colour b in pixel p modelled as (1 - t) a + t b, clipped to [0, 1]."""
    d = b - a
    return _mix_of(p, a, d, float(d @ d))


def _mix_of(p, a, d, dd: float) -> float:
    """:func:`_mix_fraction` with d = b - a and dd = d @ d already computed (per edge)."""
    if dd < 1e-9:
        return 0.5
    t = float((p - a) @ d) / dd
    # Snap near-pure pixels: with point-sampled rays every pixel is pure and the edge is the
    # pixel border; the snap keeps noise from shifting such edges.
    if t < 0.3:
        return 0.0
    if t > 0.7:
        return 1.0
    return t


def edge_u(pixels, last_left: int, first_right: int, colour_left, colour_right) -> float:
    """Sub-pixel position u of the boundary between a run ending at `last_left` and one
    starting at `first_right` (first_right - last_left - 1 unclassified pixels between).

    u = last_left + sum over pixels j in [last_left, first_right] of (1 - t_j), t_j the
    mixture fraction of the right colour: pure pixels put the edge on the pixel border,
    a mixed (area-sampled) pixel moves it inside that pixel by its mixture fraction.
    """
    rows = pixels[last_left:first_right + 1]
    rows = rows.tolist() if isinstance(rows, np.ndarray) else [list(map(float, r)) for r in rows]
    return edge_u_rows(rows, last_left, first_right, _floats3(colour_left), _floats3(colour_right), last_left)


def _floats3(colour):
    a, b, c = colour.tolist() if isinstance(colour, np.ndarray) else colour
    return float(a), float(b), float(c)


def edge_u_rows(rows, last_left: int, first_right: int, colour_left, colour_right, first_row: int = 0) -> float:
    """:func:`edge_u` from the pixels as Python lists (``rows[j - first_row]`` is pixel j's
    [r, g, b]) and the colours as (r, g, b) floats: the same arithmetic in Python floats
    (differences, a 3-term dot product summed left to right as numpy's, one division),
    without ~10 numpy calls on 3-vectors per edge."""
    l0, l1, l2 = colour_left
    d0, d1, d2 = colour_right[0] - l0, colour_right[1] - l1, colour_right[2] - l2
    dd = d0 * d0 + d1 * d1 + d2 * d2
    u = float(last_left)
    for j in range(last_left, first_right + 1):
        if dd < 1e-9:
            t = 0.5
        else:
            p0, p1, p2 = rows[j - first_row]
            t = ((p0 - l0) * d0 + (p1 - l1) * d1 + (p2 - l2) * d2) / dd
            # The snap of _mix_of: near-pure pixels put the edge on the pixel border.
            t = 0.0 if t < 0.3 else (1.0 if t > 0.7 else t)
        u += 1.0 - t
    return min(max(u, last_left + 0.0), first_right + 1.0)


def _segments(cls, key=None):
    """Maximal runs of equal cls (and key, if given): list of [start, end] inclusive."""
    n = len(cls)
    if n == 0:
        return []
    lab = cls if key is None else cls * 16 + key
    change = np.flatnonzero(lab[1:] != lab[:-1]) + 1
    starts = np.concatenate(([0], change))
    ends = np.concatenate((change - 1, [n - 1]))
    return list(zip(starts.tolist(), ends.tolist()))


def colour_runs(image, world: dict, camera, min_pixels: int = 1, max_gap: int = 1):
    """Runs of equal colour class across the image, left to right.

    Each run: {"label", "start", "end" (inclusive pixel columns), "start_u", "end_u"
    (sub-pixel edges in column units), "bearing" (of the run's centre), "width" (angular
    width [rad]), "clipped_left", "clipped_right" (the run touches the image border),
    "brightness" (median brightness factor k), "colour" (mean rgb)}. Unknown pixels form no
    run; a single unknown pixel between two runs is treated as a mixed boundary pixel
    (`max_gap`), which is where sub-pixel edges come from.
    """
    width, fov, noise = camera_params(camera, image)
    pal = palette(world, noise)
    cls, k, _, px = pal.classify(image)
    # Memoised beside the classification: the feeder, landmark and robot finders all ask
    # for the runs of the same image in one tick. Callers get their own dicts.
    key = ("runs", cls.tobytes(), px.tobytes(), width, fov, min_pixels, max_gap)
    runs = pal._memo.get(key)
    if runs is None:
        runs = _runs_from(cls, k, px, pal, width, fov, min_pixels, max_gap)
        if len(pal._memo) >= 8:
            pal._memo.pop(next(iter(pal._memo)))
        pal._memo[key] = runs
    return [dict(r) for r in runs]


def _median(values: list) -> float:
    """np.median of a short list of floats, bit for bit ((a + b) / 2 for an even count)."""
    v = sorted(values)
    n = len(v)
    half = n // 2
    return v[half] if n % 2 else (v[half - 1] + v[half]) / 2


def _run_colours(px, segments, keep):
    """Mean rgb of each segment [s, e] with keep[i] (= px[s:e+1].mean(axis=0)).

    ``segments`` must cover the image left to right without gaps (as _segments gives).
    """
    if not any(keep):
        return []
    if np.all(px == np.trunc(px)):
        # Integer-valued pixels (every rgb8 image): the sums are exact in any order, so one
        # vectorised reduction gives exactly the per-segment means.
        starts = np.fromiter((a for a, _ in segments), dtype=np.intp, count=len(segments))
        sums = np.add.reduceat(px, starts, axis=0)
        counts = np.diff(np.append(starts, len(px)))
        means = sums / counts[:, None]
        return [means[i] for i in range(len(segments)) if keep[i]]
    return [px[a:b + 1].mean(axis=0) for (a, b), k in zip(segments, keep) if k]


def _runs_from(cls, k, px, pal, width, fov, min_pixels=1, max_gap=1):
    starts, ends, classes, start_us, end_us = _run_table(cls, px, max_gap)
    segments = _segments(cls)
    cls_list = cls.tolist()
    keep = [cls_list[a] >= 0 for a, _ in segments]
    k_list = k.tolist()
    out = []
    half_fov = fov / 2.0
    labels = pal.labels
    for s, e, c, su, eu, colour in zip(starts, ends, classes, start_us, end_us, _run_colours(px, segments, keep)):
        if e - s + 1 < min_pixels:
            continue
        out.append({"label": labels[c], "start": s, "end": e, "colour": colour,
                    "brightness": _median(k_list[s:e + 1]), "start_u": su, "end_u": eu,
                    "clipped_left": s == 0, "clipped_right": e == width - 1,
                    # bearing_of_u of a scalar, written out
                    "bearing": half_fov - float(0.5 * (su + eu)) * fov / width,
                    "width": float((eu - su) * fov / width)})
    return out


def _edge_colour_row(rows, run, at_start: bool):
    """:func:`_edge_colour` from the pixels as lists: the same sums and divisions per channel."""
    s, e = run["start"], run["end"]
    if s == e:
        return tuple(c / 1 for c in rows[s])
    a, b = (rows[s], rows[s + 1]) if at_start else (rows[e - 1], rows[e])
    return (a[0] + b[0]) / 2, (a[1] + b[1]) / 2, (a[2] + b[2]) / 2


def _edge_colour(px, run, at_start: bool):
    # Reference colour of a run next to an edge: mean of up to 2 pixels at that end
    # (written out: a two-row mean is one addition and a division, exactly as numpy's).
    s, e = run["start"], run["end"]
    if s == e:
        return px[s] / 1
    if at_start:
        return (px[s] + px[s + 1]) / 2
    return (px[e - 1] + px[e]) / 2


def _run_table_loop(cls, px, max_gap, ints, us):
    """The runs of classified pixels and their sub-pixel edges, as _runs_from finds them, in
    one loop (compiled by numba, see _run_table): ints[r] = (start, end, class), us[r] =
    (start_u, end_u); returns the number of runs. The edge arithmetic is edge_u_rows' and
    _edge_colour_row's, operation by operation (no fused multiply-add, no reordering), so
    the edges are bit-identical (test/test_stack_speedups.py)."""
    n = cls.shape[0]
    m = 0
    i = 0
    while i < n:
        c = cls[i]
        j = i
        while j + 1 < n and cls[j + 1] == c:
            j += 1
        if c >= 0:
            ints[m, 0] = i
            ints[m, 1] = j
            ints[m, 2] = c
            us[m, 0] = float(i)
            us[m, 1] = float(j + 1)
            m += 1
        i = j + 1
    for r in range(m - 1):
        a_s, a_e = ints[r, 0], ints[r, 1]
        b_s, b_e = ints[r + 1, 0], ints[r + 1, 1]
        if b_s - a_e - 1 > max_gap:
            continue
        # The left run's colour at its end, the right run's at its start (_edge_colour_row).
        if a_s == a_e:
            l0, l1, l2 = px[a_e, 0] / 1, px[a_e, 1] / 1, px[a_e, 2] / 1
        else:
            l0 = (px[a_e - 1, 0] + px[a_e, 0]) / 2
            l1 = (px[a_e - 1, 1] + px[a_e, 1]) / 2
            l2 = (px[a_e - 1, 2] + px[a_e, 2]) / 2
        if b_s == b_e:
            r0, r1, r2 = px[b_s, 0] / 1, px[b_s, 1] / 1, px[b_s, 2] / 1
        else:
            r0 = (px[b_s, 0] + px[b_s + 1, 0]) / 2
            r1 = (px[b_s, 1] + px[b_s + 1, 1]) / 2
            r2 = (px[b_s, 2] + px[b_s + 1, 2]) / 2
        # edge_u_rows(rows, a_e, b_s, left, right)
        d0, d1, d2 = r0 - l0, r1 - l1, r2 - l2
        dd = d0 * d0 + d1 * d1 + d2 * d2
        u = float(a_e)
        for j in range(a_e, b_s + 1):
            if dd < 1e-9:
                t = 0.5
            else:
                t = ((px[j, 0] - l0) * d0 + (px[j, 1] - l1) * d1 + (px[j, 2] - l2) * d2) / dd
                t = 0.0 if t < 0.3 else (1.0 if t > 0.7 else t)
            u += 1.0 - t
        u = min(max(u, a_e + 0.0), b_s + 1.0)
        us[r, 1] = u
        us[r + 1, 0] = u
    return m


def _run_table_kernel():
    """The compiled _run_table_loop (see :func:`compiled`); it reads the classification's
    read-only arrays as they are."""
    def signature(types):
        ro = dict(readonly=True)
        return types.int64(types.Array(types.int64, 1, "C", **ro), types.Array(types.float64, 2, "C", **ro),
                           types.int64, types.Array(types.int64, 2, "C"), types.Array(types.float64, 2, "C"))
    return compiled(_run_table_loop, signature)


def _run_table(cls, px, max_gap: int = 1):
    """(starts, ends, classes, start_us, end_us) of the runs, as Python lists."""
    kernel = _run_table_kernel()
    if kernel is None or cls.dtype != np.int64 or px.dtype != np.float64 or not (
            cls.flags.c_contiguous and px.flags.c_contiguous) or px.ndim != 2 or px.shape[1:] != (3,):
        runs = _runs_python(cls, px, max_gap)
        return ([r[0] for r in runs], [r[1] for r in runs], [r[2] for r in runs],
                [r[3] for r in runs], [r[4] for r in runs])
    n = len(cls)
    ints, us = np.empty((n, 3), dtype=np.int64), np.empty((n, 2))
    if cls.flags.writeable or px.flags.writeable:
        cls, px = _read_only(cls), _read_only(px)
    m = kernel(cls, px, max_gap, ints, us)
    starts, ends, classes = ints[:m].T.tolist()
    start_us, end_us = us[:m].T.tolist()
    return starts, ends, classes, start_us, end_us


def _read_only(a):
    view = a.view()
    view.setflags(write=False)
    return view


def _runs_python(cls, px, max_gap):
    """_run_table_loop in Python: [(start, end, class, start_u, end_u)] (its reference)."""
    rows = px.tolist()
    runs = [[s, e, int(cls[s]), float(s), float(e + 1)] for s, e in _segments(cls) if cls[s] >= 0]
    for a, b in zip(runs, runs[1:]):
        if b[0] - a[1] - 1 <= max_gap:
            u = edge_u_rows(rows, a[1], b[0], _edge_colour_row(rows, {"start": a[0], "end": a[1]}, False),
                            _edge_colour_row(rows, {"start": b[0], "end": b[1]}, True))
            a[4] = u
            b[3] = u
    return [tuple(r) for r in runs]


def _table(image, world, camera):
    """(width, fov, palette, run table) of ``image``; the table is memoised beside the
    classification (the feeder and landmark finders read the same image each tick)."""
    width, fov, noise = camera_params(camera, image)
    pal = palette(world, noise)
    cls, _, _, px = pal.classify(image)
    return width, fov, pal, run_table(pal, cls, px)


def run_table(pal: Palette, cls, px):
    """The run table (see :func:`_run_table`) of the classification ``cls``, ``px`` that
    ``pal.classify`` returned, memoised beside it: the feeder and landmark finders and the
    localisation's features read the same image each tick."""
    key = ("table", id(cls))
    hit = pal._memo.get(key)
    if hit is not None and hit[0] is cls:
        return hit[1]
    table = _run_table(cls, px)
    if len(pal._memo) >= 8:
        pal._memo.pop(next(iter(pal._memo)))
    pal._memo[key] = (cls, table)          # holding cls keeps its id unique
    return table


# ---------------------------------------------------------------- object finders

def _distance_from_width(radius: float, width: float):
    # A cylinder of radius R at centre distance d subtends 2 asin(R/d).
    half = 0.5 * width
    if half <= 1e-6:
        return math.inf
    return radius / math.sin(min(half, math.pi / 2 - 1e-6))


def find_feeder(image, world: dict, camera):
    """The feeder in view: {"bearing", "width", "distance_estimate", "full": bool,
    "clipped": bool} or None.

    The widest feeder-coloured run (full or empty) wins. The distance follows from the
    angular width and the feeder radius; it is an over-estimate when the feeder is cut by
    the image border ("clipped") or partly occluded.
    """
    # The runs of colour_runs, read from its run table (no dicts for the other runs).
    width, fov, pal, (starts, ends, classes, start_us, end_us) = _table(image, world, camera)
    feeder = pal.feeder_classes
    best = None
    for s, e, c, su, eu in zip(starts, ends, classes, start_us, end_us):
        if c in feeder:
            w = float((eu - su) * fov / width)
            if best is None or w > best[0]:          # max(): the first of the widest
                best = (w, s, e, c, su, eu)
    if best is None:
        return None
    w, s, e, c, su, eu = best
    return {"bearing": fov / 2.0 - float(0.5 * (su + eu)) * fov / width, "width": w,
            "distance_estimate": _distance_from_width(float(world["feeder"]["radius"]), w),
            "full": feeder[c], "clipped": bool(s == 0 or e == width - 1)}


def _robot_entry(world, colour):
    for rb in world.get("robots", []):
        if isinstance(colour, str) and rb.get("name") == colour:
            return rb
        if not isinstance(colour, str) and list(rb.get("colour", [])) == [int(c) for c in colour]:
            return rb
    return None


def find_robot(image, world: dict, camera, colour, radius: float | None = None):
    """Another robot in view: {"bearing", "width", "distance_estimate", "clipped"} or None.

    `colour` is the robot's rgb8 colour (world robots[].colour) or its name. The distance
    uses `radius`, else the robot entry's "radius", else the Khepera I body radius.
    """
    width, fov, noise = camera_params(camera, image)
    entry = _robot_entry(world, colour)
    if entry is not None:
        label = robot_label(entry["name"])
        pal = palette(world, noise)
    else:
        if isinstance(colour, str):
            raise ValueError(f"no robot named {colour!r} in the world")
        # A colour that is not in the world file: classify with it as an extra class.
        label = "robot:?"
        pal = Palette(world, noise, extra_colours={label: list(colour)})
    if radius is None:
        radius = float((entry or {}).get("radius", DEFAULT_ROBOT_RADIUS))
    cls, k, _, px = pal.classify(image)
    runs = [r for r in _runs_from(cls, k, px, pal, width, fov) if r["label"] == label]
    if not runs:
        return None
    r = max(runs, key=lambda r: r["width"])
    return {"bearing": r["bearing"], "width": r["width"],
            "distance_estimate": _distance_from_width(radius, r["width"]),
            "clipped": bool(r["clipped_left"] or r["clipped_right"])}


def visible_landmarks(image, world: dict, camera):
    """Landmark panels in view: {name: {"bearing", "width", "clipped"}}.

    A panel split by an occluder is reported as the span from its first to its last run
    (the panel lies behind the occluder), bearing = centre of that span.
    """
    width, fov, pal, (starts, ends, classes, start_us, end_us) = _table(image, world, camera)
    names = pal.landmark_names
    spans: dict = {}
    for s_, e_, c, su, eu in zip(starts, ends, classes, start_us, end_us):
        name = names.get(c)
        if name is None:
            continue
        s = spans.setdefault(name, [su, eu, False])
        s[0] = min(s[0], su)
        s[1] = max(s[1], eu)
        s[2] = s[2] or s_ == 0 or e_ == width - 1
    return {name: {"bearing": fov / 2.0 - float(0.5 * (a + b)) * fov / width,     # bearing_of_u
                   "width": float((b - a) * fov / width), "clipped": bool(c)}
            for name, (a, b, c) in spans.items()}
