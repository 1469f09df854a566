"""Position sense: robot pose (x, y, yaw) from one 1-D camera image of the landmark panels.

Known points, from the world file's landmark map (any rectangle centred at the origin, see
docs/worlds.md). A landmark is a coloured panel, either in an arena corner running `extent`
metres along both walls, or on one wall centred at `at`; every wall has its own shading
factor. So a panel yields up to three image features with known world positions:
  - its two ends: panel colour <-> wall grey (`extent` from the corner along each wall, or
    `at` -/+ extent/2 along its wall);
  - for a corner panel, the corner: the brightness step inside the panel between its two
    differently shaded walls.
A transition is used only when it is a genuine panel/wall boundary: the pixel on the other
side must be wall grey at the shading of the *same* wall (an occluding obstacle, feeder or
robot cuts the panel at its own silhouette, which is not a known point), resp. the other
half of the same panel for the corner. Unmarked corners (no landmark) give the grey/grey
shading step between their two walls as a known point too.

Resection. From >= 3 bearings to known points: a closed-form linear initial guess (the
bearing constraints are linear in (cos yaw, sin yaw, and the position rotated into the robot
frame)), then Gauss-Newton on the angular residuals. The fix is rejected (None) when it lies
outside the arena, when the residuals exceed the pixel quantisation, or when the geometry is
ill-conditioned (e.g. the robot on the circle through three points of one panel).

Pure numpy; ~0.2-0.5 ms per call for a 60-pixel image.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from paper_trees.vision import (WALL, Palette, camera_params, compiled, edge_u,
                                    edge_u_rows, landmark_label, palette, run_table)
from paper_trees.vision import load_kernels as load_vision_kernels

_TWO_PI = 2.0 * math.pi


def _wrap(a):
    return (a + math.pi) % _TWO_PI - math.pi


def _pose_xyyaw(pose):
    if isinstance(pose, Mapping):
        return float(pose["x"]), float(pose["y"]), float(pose["yaw"])
    return float(pose[0]), float(pose[1]), float(pose[2])


def bearing_to(pose, point) -> float:
    """Bearing [rad, CCW positive, in (-pi, pi]] of world `point` (x, y) seen from `pose`
    ({"x","y","yaw"} or (x, y, yaw))."""
    x, y, yaw = _pose_xyyaw(pose)
    return _wrap(math.atan2(point[1] - y, point[0] - x) - yaw)


def in_field_of_view(pose, point, fov: float, margin: float = 0.0) -> bool:
    """True if `point` lies within the camera's field of view `fov` [rad] seen from `pose`,
    at least `margin` [rad] inside its borders."""
    return abs(bearing_to(pose, point)) <= fov / 2.0 - margin


# ---------------------------------------------------------------- world geometry

# The world file's wall convention (docs/worlds.md, khepera_sim.arena, which the robot side
# does not import): inner faces traversed clockwise, each wall's start on the left as seen
# from inside facing it. Per wall: its start and direction as multiples of the half extents.
_WALL_START = {"north": ((-1, 1), (1, 0)), "east": ((1, 1), (0, -1)),
               "south": ((1, -1), (-1, 0)), "west": ((-1, -1), (0, 1))}
# Corner (sx, sy) -> (wall ending there, wall starting there).
_CORNER_WALLS = {(1, 1): ("north", "east"), (1, -1): ("east", "south"),
                 (-1, -1): ("south", "west"), (-1, 1): ("west", "north")}


def arena_half(arena) -> tuple:
    """(half width, half height) of the arena: `size` is a number or [width, height]."""
    size = arena["size"]
    if isinstance(size, (list, tuple)):
        return float(size[0]) / 2.0, float(size[1]) / 2.0
    return float(size) / 2.0, float(size) / 2.0


def _wall_point(wall, along, hx, hy):
    """The point of `wall` whose along-wall coordinate (x on north/south, y on east/west) is `along`."""
    (sx, sy), _ = _WALL_START[wall]
    return (along, sy * hy) if wall in ("north", "south") else (sx * hx, along)


def landmark_point(lm: Mapping, world: dict) -> tuple:
    """Where a landmark is: its corner (a corner panel) or its panel's centre (a wall panel)."""
    if "corner" in lm:
        return float(lm["corner"][0]), float(lm["corner"][1])
    hx, hy = arena_half(world["arena"])
    return _wall_point(lm["wall"], float(lm["at"]), hx, hy)


class LandmarkGeometry:
    """Known points of one world: per landmark its walls (left/right as seen from inside),
    the world positions of both panel ends and, for a corner panel, the corner; plus the
    corners without a corner panel."""

    def __init__(self, world: dict):
        arena = world["arena"]
        hx, hy = arena_half(arena)
        self.half = (hx, hy)
        shading = arena.get("shading") or {}
        self.shading = {w: float(shading.get(w, 1.0)) for w in ("north", "east", "south", "west")}
        self.landmarks = []
        marked = set()
        for lm in world.get("landmarks", []):
            if "corner" in lm:
                entry = self._corner_panel(lm, marked)
            else:
                entry = self._wall_panel(lm, hx, hy)
            entry.update(name=lm["name"], label=landmark_label(lm["name"]),
                         s_left=self.shading[entry["left"]], s_right=self.shading[entry["right"]])
            self.landmarks.append(entry)
        self.plain_corners = []
        for (sx, sy), (left, right) in _CORNER_WALLS.items():
            if (sx, sy) in marked:
                continue
            self.plain_corners.append({"corner": (sx * hx, sy * hy), "left": left, "right": right,
                                       "s_left": self.shading[left], "s_right": self.shading[right]})

    @staticmethod
    def _corner_panel(lm, marked):
        cx, cy = float(lm["corner"][0]), float(lm["corner"][1])
        sx, sy = (1 if cx > 0 else -1), (1 if cy > 0 else -1)
        marked.add((sx, sy))
        ext = float(lm["extent"])
        # Facing the corner, the wall ending there is on the left, the one starting there
        # on the right; each end lies `extent` from the corner along its wall.
        left, right = _CORNER_WALLS[(sx, sy)]
        ends = {}
        for wall in (left, right):
            horizontal = wall in ("north", "south")
            ends[wall] = (cx - sx * ext, cy) if horizontal else (cx, cy - sy * ext)
        return {"corner": (cx, cy), "left": left, "right": right,
                "left_end": ends[left], "right_end": ends[right]}

    @staticmethod
    def _wall_panel(lm, hx, hy):
        wall, at, ext = lm["wall"], float(lm["at"]), float(lm["extent"])
        _, (dx, dy) = _WALL_START[wall]
        step = (dx + dy) * ext / 2.0      # the along-wall coordinate grows (+1) or falls (-1) along the wall
        # Both ends on one wall (one shading): no corner inside the panel.
        return {"corner": None, "left": wall, "right": wall,
                "left_end": _wall_point(wall, at - step, hx, hy), "right_end": _wall_point(wall, at + step, hx, hy)}


_GEOMS: dict = {}


_GEO_BY_ID: dict = {}


def _geometry(world):
    # Same world object every tick (a schema's read-only params): skip the fingerprint.
    known = _GEO_BY_ID.get(id(world))
    if known is not None and known[0] is world:
        return known[1]
    geo = _geometry_by_key(world)
    if len(_GEO_BY_ID) > 32:
        _GEO_BY_ID.clear()
    _GEO_BY_ID[id(world)] = (world, geo)
    return geo


def _geometry_by_key(world):
    key = (repr(world.get("arena")), repr(world.get("landmarks")))
    g = _GEOMS.get(key)
    if g is None:
        if len(_GEOMS) > 32:
            _GEOMS.clear()
        g = _GEOMS[key] = LandmarkGeometry(world)
    return g


# ---------------------------------------------------------------- feature extraction

def _best_split(side):
    """Index m (0..n) minimising disagreements with 'first m pixels left (0), rest right (1)'.

    Robust to single noisy pixels; returns (m, errors) (the first m on ties)."""
    side = [int(v) for v in side]
    n = len(side)
    total = sum(side)
    # errors(m) = #right among [0, m) + #left among [m, n); plain Python: n is a few pixels.
    best_m, best_err = 0, n - total
    right_before = 0
    for m in range(1, n + 1):
        right_before += side[m - 1]
        err = right_before + (n - m) - (total - right_before)
        if err < best_err:
            best_m, best_err = m, err
    return best_m, best_err


def _panel_split(K, j, s, e, s_left, s_right):
    """_best_split of the panel pixels s..e of class j: which wall each lies on, the nearer
    of the two shading levels by its brightness K[i, j] (the reference of _panel_split_loop)."""
    return _best_split([abs(k - s_right) < abs(k - s_left) for k in K[s:e + 1, j].tolist()])


def _panel_split_loop(K, j, s, e, s_left, s_right):
    """:func:`_panel_split` in one loop (compiled, see _panel_split_kernel): the same
    differences, absolute values and comparisons, then _best_split's integer counts."""
    n = e - s + 1
    total = 0
    for i in range(s, e + 1):
        if abs(K[i, j] - s_right) < abs(K[i, j] - s_left):
            total += 1
    best_m, best_err = 0, n - total
    right_before = 0
    for m in range(1, n + 1):
        k = K[s + m - 1, j]
        if abs(k - s_right) < abs(k - s_left):
            right_before += 1
        err = right_before + (n - m) - (total - right_before)
        if err < best_err:
            best_m, best_err = m, err
    return best_m, best_err


def _panel_split_kernel(K):
    """The compiled _panel_split_loop for K (the classification's read-only (W, classes)
    float64 array), or None (then _panel_split runs)."""
    if K.dtype != np.float64 or K.ndim != 2 or not K.flags.c_contiguous or K.flags.writeable:
        return None
    return compiled(_panel_split_loop, lambda types: types.UniTuple(types.int64, 2)(
        types.Array(types.float64, 2, "C", readonly=True), types.int64, types.int64, types.int64,
        types.float64, types.float64))


def _grey_neighbour(cls, kwall, wall_idx, j, step, expected, tol, n):
    """Index of the wall-grey pixel at `expected` shading next to a run end (pixel j,
    direction step = -1 left / +1 right), allowing one mixed/unknown pixel between; None if
    the neighbour is anything else (occluder, other wall, image border)."""
    for d in (1, 2):
        i = j + step * d
        if i < 0 or i >= n:
            return None
        if cls[i] == wall_idx:
            return i if abs(kwall[i] - expected) <= tol else None
        if cls[i] >= 0:
            return None          # a classified non-grey pixel: occluder
    return None


def find_features(image, world: dict, camera):
    """Known world points visible in `image`: list of (u, (x, y), kind, landmark name).

    u is the sub-pixel column coordinate of the feature (bearing = fov/2 - u * fov/W),
    kind is "left_end", "corner", "right_end" (panel features) or "plain_corner".
    """
    width, fov, noise = camera_params(camera, image)
    pal = palette(world, noise)
    cls, _, K, px = pal.classify(image)
    return _features(cls, K, px, pal, _geometry(world), width)


def _features(cls, K, px, pal: Palette, geo: LandmarkGeometry, n):
    feats = []
    wall_idx = pal.index[WALL]
    kwall = K[:, wall_idx]
    wall_grey = pal.colours[wall_idx]
    tol = float(pal.level_tol[wall_idx])
    # Python lists and the runs grouped by class once: the loops below touch single pixels,
    # where numpy scalars cost more than the work.
    cls_list = cls.tolist()
    kwall_list = kwall.tolist()
    starts, ends, classes, _, _ = run_table(pal, cls, px)     # memoised: the finders read it too
    runs_of: dict = {}
    for s, e, c in zip(starts, ends, classes):
        runs_of.setdefault(c, []).append((s, e))

    def edge(last_left, first_right, left, right):
        # edge_u_rows on the few pixels it reads (the same Python floats as px.tolist())
        return edge_u_rows(px[last_left:first_right + 1].tolist(), last_left, first_right, left, right,
                           first_row=last_left)
    panel_split = _panel_split_kernel(K) or _panel_split
    for lm, j, grey_l, grey_r, col_l, col_r, distinct in _landmark_constants(pal, geo):
        runs = runs_of.get(j)
        if not runs:
            continue
        for s, e in runs:
            if distinct:
                # Which wall each panel pixel lies on: the nearer of the two shading levels.
                m, err = panel_split(K, j, s, e, lm["s_left"], lm["s_right"])
                if err > max(1, (e - s + 1) // 5):
                    continue        # no clean left|right pattern: not a panel we understand
                has_left, has_right = m > 0, m < (e - s + 1)
            else:
                # Equal shading on both walls: no visible corner; assume both halves.
                m, has_left, has_right = None, True, True
            if has_left:
                i = _grey_neighbour(cls_list, kwall_list, wall_idx, s, -1, lm["s_left"], tol, n)
                if i is not None:
                    u = edge(i, s, grey_l, col_l)
                    feats.append((u, lm["left_end"], "left_end", lm["name"]))
            if has_right:
                i = _grey_neighbour(cls_list, kwall_list, wall_idx, e, +1, lm["s_right"], tol, n)
                if i is not None:
                    u = edge(e, i, col_r, grey_r)
                    feats.append((u, lm["right_end"], "right_end", lm["name"]))
            if distinct and has_left and has_right and lm["corner"] is not None:
                c = s + m
                u = edge(c - 1, c, col_l, col_r)
                feats.append((u, lm["corner"], "corner", lm["name"]))
    if geo.plain_corners:
        feats.extend(_plain_corner_features(cls, kwall, px, wall_idx, wall_grey, geo, tol, n))
    feats.sort(key=lambda f: f[0])
    return feats


_LANDMARK_CONSTANTS: dict = {}


def _landmark_constants(pal: Palette, geo: LandmarkGeometry) -> list:
    """Per landmark of ``geo`` that ``pal`` knows: (landmark, class index, the edge colours
    grey left/right and panel left/right as (r, g, b) floats, distinct), made once per
    palette and geometry (the same numpy products as per image before)."""
    key = (id(pal), id(geo))
    known = _LANDMARK_CONSTANTS.get(key)
    if known is not None and known[0] is pal and known[1] is geo:
        return known[2]
    wall_grey = pal.colours[pal.index[WALL]]
    out = []
    for lm in geo.landmarks:
        j = pal.index.get(lm["label"])
        if j is None:
            continue
        col = pal.colours[j]
        grey_l, grey_r = tuple((wall_grey * lm["s_left"]).tolist()), tuple((wall_grey * lm["s_right"]).tolist())
        col_l, col_r = tuple((col * lm["s_left"]).tolist()), tuple((col * lm["s_right"]).tolist())
        # The corner is a brightness step only if the two walls' shading levels are 6 sigmas
        # of the pixel noise in k apart (k noise: noise_sd / |colour|); closer levels, as in
        # a world whose adjacent walls are lit alike, fake steps anywhere in the panel.
        distinct = abs(lm["s_left"] - lm["s_right"]) > max(0.03, 6.0 * pal.noise_sd / math.sqrt(pal.cc[j]))
        out.append((lm, j, grey_l, grey_r, col_l, col_r, distinct))
    if len(_LANDMARK_CONSTANTS) > 32:
        _LANDMARK_CONSTANTS.clear()
    _LANDMARK_CONSTANTS[key] = (pal, geo, out)       # holding both keeps their ids unique
    return out


def _plain_corner_features(cls, kwall, px, wall_idx, wall_grey, geo, tol, n, need=2):
    # An unmarked corner is a brightness step inside grey wall: `need` pixels on each side
    # at the two walls' shading levels (noise on one pixel must not fake a corner).
    out = []
    if n < 2 * need:
        return out
    for pc in geo.plain_corners:
        if abs(pc["s_left"] - pc["s_right"]) < 2 * tol:
            continue
        on_l = (cls == wall_idx) & (np.abs(kwall - pc["s_left"]) <= tol)
        on_r = (cls == wall_idx) & (np.abs(kwall - pc["s_right"]) <= tol)
        # ok[c - need] for c in need .. n - need: `need` pixels left of c on the left
        # wall's level and `need` from c on the right wall's (all windows at once).
        ok = np.ones(n - 2 * need + 1, dtype=bool)
        for d in range(need):
            ok &= on_l[d:n - 2 * need + 1 + d] & on_r[need + d:n - need + 1 + d]
        for c in (np.flatnonzero(ok) + need).tolist():
            u = edge_u(px, c - 1, c, wall_grey * pc["s_left"], wall_grey * pc["s_right"])
            out.append((u, pc["corner"], "plain_corner", None))
    return out


# ---------------------------------------------------------------- resection

def _linear_guess(beta, P):
    """Closed-form pose from bearings beta (N,) to points P (N, 2), N >= 3.

    With c = cos yaw, s = sin yaw and (m, n) = R(-yaw) t the robot position in its own
    frame, the point's robot-frame coordinates q = R(-yaw) P - (m, n) must be parallel to
    (cos beta, sin beta): q_x sin beta - q_y cos beta = 0, linear and homogeneous in
    (c, s, m, n). The smallest right singular vector solves it up to scale and sign.
    """
    sb, cb = np.sin(beta), np.cos(beta)
    px, py = P[:, 0], P[:, 1]
    A = np.stack((px * sb - py * cb, py * sb + px * cb, -sb, cb), axis=1)
    v = np.linalg.svd(A)[2][-1]
    v = v / math.hypot(v[0], v[1])
    c, s, m, nn = v
    # Sign: the points must lie in front of the rays, not behind.
    qx = c * px + s * py - m
    qy = -s * px + c * py - nn
    if np.add.reduce(qx * cb + qy * sb) < 0:        # = np.sum, minus the wrapper
        c, s, m, nn = -c, -s, -m, -nn
    return np.array([c * m - s * nn, s * m + c * nn, math.atan2(s, c)])


def _residuals(pose, beta, P):
    d = P - pose[:2]
    return (np.arctan2(d[:, 1], d[:, 0]) - pose[2] - beta + math.pi) % _TWO_PI - math.pi, d


_EPS_EYE = 1e-12 * np.eye(3)


def _jacobian(d, rho2):
    """Rows (dy / rho^2, -dx / rho^2, -1): the same array np.stack(..., axis=1) builds."""
    J = np.empty((len(d), 3))
    J[:, 0] = d[:, 1] / rho2
    J[:, 1] = -d[:, 0] / rho2
    J[:, 2] = -1.0
    return J


def load_kernels() -> None:
    """Compile (or load from numba's disk cache) every kernel localisation uses, the
    camera's included, now rather than at the first image (PositionSense.warm_up)."""
    load_vision_kernels()
    compiled(_guess_loop, _GUESS_SIGNATURE)
    compiled(_gauss_newton_loop, _GAUSS_NEWTON_SIGNATURE)
    compiled(_inverse_loop, _INVERSE_SIGNATURE)
    K = np.zeros((1, 1))
    K.flags.writeable = False            # the classification's arrays are read-only
    _panel_split_kernel(K)


def _terms(pose, beta, P):
    """(residuals r (N,), Jacobian J (N, 3)) at ``pose`` (numpy: the reference)."""
    r, d = _residuals(pose, beta, P)
    return r, _jacobian(d, np.maximum(np.add.reduce(d * d, axis=1), 1e-12))


def resect(beta, P, iterations: int = 8):
    """Least-squares pose (x, y, yaw) from bearings `beta` (N,) to world points `P` (N, 2).

    Returns (pose (3,), residuals (N,), JtJ (3, 3)) or None if degenerate. Gauss-Newton on
    the wrapped angular residuals, started from the linear closed-form solution. Runs as
    two compiled kernels (_guess_loop, _gauss_newton_loop: ~25 us instead of ~150 us a
    call, bit for bit the same numbers) where numba is there, else :func:`_resect_numpy`.
    """
    beta = np.ascontiguousarray(beta, dtype=float)
    P = np.ascontiguousarray(P, dtype=float)
    guess = compiled(_guess_loop, _GUESS_SIGNATURE)
    refine = compiled(_gauss_newton_loop, _GAUSS_NEWTON_SIGNATURE)
    if guess is None or refine is None or P.ndim != 2 or P.shape[1:] != (2,) or beta.shape != P.shape[:1]:
        return _resect_numpy(beta, P, iterations)
    # numpy's sin and cos (numba's are the C library's, which numpy need not use everywhere)
    sb, cb = np.sin(beta), np.cos(beta)
    v = np.empty(4)
    pose, r, JtJ = np.empty(3), np.empty(len(P)), np.empty((3, 3))
    try:
        guess(P, sb, cb, v)
        # Python's hypot, as _linear_guess: its result is not always the C library's.
        refine(beta, P, sb, cb, v, math.hypot(v[0], v[1]), int(iterations), pose, r, JtJ)
    except np.linalg.LinAlgError:
        return None
    return pose, r, JtJ


def _guess_loop(P, sb, cb, v_out):
    """_linear_guess up to its normalisation, compiled: the matrix A of the sines ``sb`` and
    cosines ``cb`` of the bearings and the last row of A's V^T (numba's svd calls the
    LAPACK routine numpy's does, gesdd)."""
    n = P.shape[0]
    A = np.empty((n, 4))
    for i in range(n):
        A[i, 0] = P[i, 0] * sb[i] - P[i, 1] * cb[i]
        A[i, 1] = P[i, 1] * sb[i] + P[i, 0] * cb[i]
        A[i, 2] = -sb[i]
        A[i, 3] = cb[i]
    vt = np.linalg.svd(A)[2]
    for j in range(4):
        v_out[j] = vt[3, j]


def _gauss_newton_loop(beta, P, sb, cb, v, h, iterations, pose_out, r_out, JtJ_out):
    """The rest of :func:`_resect_numpy` after the svd, compiled: the same float operations
    in numpy's order (add.reduce of a short array sums from its first element on; J.T @ J
    and J.T @ r as BLAS computes them; solve is LAPACK's gesv, as numpy's)."""
    n = P.shape[0]
    c, s, m, nn = v[0] / h, v[1] / h, v[2] / h, v[3] / h
    # Sign: the points must lie in front of the rays, not behind.
    total = 0.0
    for i in range(n):
        qx = c * P[i, 0] + s * P[i, 1] - m
        qy = -s * P[i, 0] + c * P[i, 1] - nn
        term = qx * cb[i] + qy * sb[i]
        total = term if i == 0 else total + term
    if total < 0:
        c, s, m, nn = -c, -s, -m, -nn
    x, y, yaw = c * m - s * nn, s * m + c * nn, math.atan2(s, c)
    J = np.empty((n, 3))
    steps, done = 0, iterations <= 0
    while True:
        # _terms at (x, y, yaw): per point the operations of _residuals and _jacobian
        # (atan2 is the C library's, as numpy's; the wrap is Python's/numpy's floor modulo).
        for i in range(n):
            dx = P[i, 0] - x
            dy = P[i, 1] - y
            r_out[i] = (math.atan2(dy, dx) - yaw - beta[i] + math.pi) % _TWO_PI - math.pi
            rho2 = dx * dx + dy * dy
            if not rho2 >= 1e-12:          # np.maximum(rho2, 1e-12), which keeps a NaN
                rho2 = rho2 if rho2 != rho2 else 1e-12
            J[i, 0] = dy / rho2
            J[i, 1] = -dx / rho2
            J[i, 2] = -1.0
        if done:
            break
        JtJ = J.T @ J
        for a in range(3):
            for b in range(3):
                JtJ[a, b] += 1e-12 if a == b else 0.0       # + _EPS_EYE
        step = np.linalg.solve(JtJ, -(J.T @ r_out))
        x, y, yaw = x + step[0], y + step[1], yaw + step[2]
        steps += 1
        done = steps >= iterations or (abs(step[0]) + abs(step[1]) < 1e-7 and abs(step[2]) < 1e-7)
    JtJ_out[:, :] = J.T @ J
    pose_out[0], pose_out[1] = x, y
    pose_out[2] = (yaw + math.pi) % _TWO_PI - math.pi        # _wrap


def _inverse_loop(A, out):
    """np.linalg.inv of a 3 x 3 ``A`` into ``out``, compiled: numpy's inv is LAPACK's gesv
    with the identity on the right, as here (bit for bit; ~1 us instead of ~12 us)."""
    out[:, :] = np.linalg.solve(A, np.eye(3))


def _inverse(A):
    """The inverse of the 3 x 3 matrix ``A`` (LinAlgError if singular)."""
    kernel = compiled(_inverse_loop, _INVERSE_SIGNATURE)
    if kernel is None:
        return np.linalg.inv(A)
    out = np.empty((3, 3))
    kernel(np.ascontiguousarray(A, dtype=float), out)
    return out


_INVERSE_SIGNATURE = "void(float64[:, ::1], float64[:, ::1])"
_GUESS_SIGNATURE = "void(float64[:, ::1], float64[::1], float64[::1], float64[::1])"
_GAUSS_NEWTON_SIGNATURE = ("void(float64[::1], float64[:, ::1], float64[::1], float64[::1], float64[::1], float64,"
                           " int64, float64[::1], float64[::1], float64[:, ::1])")


def _resect_numpy(beta, P, iterations: int = 8):
    """:func:`resect` in numpy (the kernels' reference, and where numba is missing)."""
    try:
        pose = _linear_guess(beta, P)
    except np.linalg.LinAlgError:
        return None
    JtJ = None
    for _ in range(iterations):
        # d/dx atan2(dy, dx) with dx = Px - x: +dy/rho^2; d/dy: -dx/rho^2; d/dyaw: -1.
        r, J = _terms(pose, beta, P)
        JtJ = J.T @ J
        try:
            step = np.linalg.solve(JtJ + _EPS_EYE, -J.T @ r)
        except np.linalg.LinAlgError:
            return None
        pose = pose + step
        s0, s1, s2 = step.tolist()      # Python floats: the same abs and sum, no numpy scalars
        if abs(s0) + abs(s1) < 1e-7 and abs(s2) < 1e-7:
            break
    r, J = _terms(pose, beta, P)
    pose[2] = _wrap(pose[2])
    return pose, r, J.T @ J


def _worst(r) -> float:
    """The largest absolute residual, NaN if any is NaN: np.max(np.abs(r)) in Python floats
    (r has a few entries, at least one)."""
    values = r.tolist()
    worst = max(map(abs, values))
    return worst if all(v == v for v in values) else math.nan


def localize(image, world: dict, camera, max_residual_px: float = 1.0, max_std: float = 0.05,
             margin: float = 0.01):
    """Robot pose from one camera image, or None when it cannot be localized.

    Returns {"x", "y", "yaw" (REP-103, arena frame), "points": number of known points used,
    "residual": RMS angular residual [rad], "std_xy": predicted position std [m],
    "std_yaw": predicted heading std [rad], "landmarks": names of the panels used}.

    None when fewer than 3 known points are visible, the solution lies outside the arena
    (by more than `margin`), any residual exceeds `max_residual_px` pixels (after trying to
    drop one outlier when >= 5 points remain redundant), or the predicted position std
    (pixel quantisation noise propagated through the geometry) exceeds `max_std` metres.
    """
    width, fov, noise = camera_params(camera, image)
    pal = palette(world, noise)
    cls, _, K, px = pal.classify(image)
    geo = _geometry(world)
    feats = _features(cls, K, px, pal, geo, width)
    if len(feats) < 3:
        return None
    # bearing_of_u of each feature's column, in Python floats (the same operations)
    beta = np.array([fov / 2.0 - f[0] * fov / width for f in feats])
    P = np.array([f[1] for f in feats], dtype=float)
    pix = fov / width
    limit = max_residual_px * pix
    sol = resect(beta, P)
    used = None                          # every feature, unless one is dropped
    if sol is not None and _worst(sol[1]) > limit and len(feats) >= 5:
        # One bad feature (e.g. an occluder edge that passed the grey test): drop the
        # worst-fitting one if the rest still over-determine the pose.
        best = None
        for drop in range(len(feats)):
            keep = np.arange(len(feats)) != drop
            s2 = resect(beta[keep], P[keep])
            if s2 is not None and (best is None or _worst(s2[1]) < _worst(best[0][1])):
                best = (s2, keep)
        if best is not None:
            sol, used = best
    if sol is None:
        return None
    pose, r, JtJ = sol
    if _worst(r) > limit:
        return None
    x, y, yaw = pose.tolist()
    hx, hy = geo.half
    if abs(x) > hx + margin or abs(y) > hy + margin:
        return None
    # Quantisation noise of a point-sampled edge: uniform over one pixel, std pix / sqrt(12):
    # the covariance is inv(JtJ) * q (its diagonal read in Python floats, the same products).
    try:
        inv = _inverse(JtJ).tolist()
    except np.linalg.LinAlgError:
        return None
    q = pix * pix / 12.0
    std_xy = math.sqrt(max(inv[0][0] * q + inv[1][1] * q, 0.0))
    if not math.isfinite(std_xy) or std_xy > max_std:
        return None
    kept = feats if used is None else [f for f, u in zip(feats, used.tolist()) if u]
    names = sorted({f[3] for f in kept if f[3]})
    return {"x": x, "y": y, "yaw": yaw,
            "points": len(kept), "residual": math.sqrt(float(np.add.reduce(r * r)) / len(r)),   # = np.mean
            "std_xy": std_xy, "std_yaw": math.sqrt(max(inv[2][2] * q, 0.0)),
            "landmarks": names}
