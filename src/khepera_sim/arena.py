"""Geometry of a world file: the arena's walls, the landmark panels along them, box obstacles.

Pure Python (no numpy, no physics), shared by the loader's checks (config), the world's
construction (world, markers) and the world family (worldgen). docs/worlds.md describes the
schema; in short:

- `arena.size` is a number (a square) or `[width, height]`; the arena is centred at the
  origin, x east, y north.
- The walls' inner faces are traversed clockwise, each from its `start` to its `end`:
  north west->east, east north->south, south east->west, west south->north. Seen from
  inside, facing a wall, its start is on the left.
- A landmark is a coloured panel: either `corner: [x, y]` (an arena corner) with `extent`
  metres along both walls that meet there, or `wall: <name>` with `at` (the world coordinate
  of the panel's centre along that wall: x on north/south, y on east/west) and `extent`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

WALL_NAMES = ("north", "east", "south", "west")

# Wall -> (start, end) of its inner face as multiples of the half extents (clockwise order).
WALL_ENDS = {
    "north": ((-1, 1), (1, 1)),
    "east": ((1, 1), (1, -1)),
    "south": ((1, -1), (-1, -1)),
    "west": ((-1, -1), (-1, 1)),
}


def half_extents(arena: dict) -> tuple:
    """(half width, half height) of `arena` (its `size`: a number or [width, height])."""
    size = arena["size"]
    if isinstance(size, (list, tuple)):
        return float(size[0]) / 2.0, float(size[1]) / 2.0
    return float(size) / 2.0, float(size) / 2.0


def wall_face(name: str, hx: float, hy: float) -> tuple:
    """((x0, y0), (x1, y1), length) of wall `name`'s inner face."""
    (sx0, sy0), (sx1, sy1) = WALL_ENDS[name]
    a, b = (sx0 * hx, sy0 * hy), (sx1 * hx, sy1 * hy)
    return a, b, math.hypot(b[0] - a[0], b[1] - a[1])


def wall_point(name: str, d: float, hx: float, hy: float) -> tuple:
    """The point `d` metres from wall `name`'s start along its inner face."""
    a, b, length = wall_face(name, hx, hy)
    t = d / length
    return a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])


def along_to_distance(name: str, at: float, hx: float, hy: float) -> float:
    """Distance from wall `name`'s start of the point with along-wall coordinate `at`."""
    return {"north": at + hx, "east": hy - at, "south": hx - at, "west": at + hy}[name]


def corner_walls(corner, hx: float, hy: float):
    """(wall ending at `corner`, wall starting there), or None if it is no arena corner."""
    x, y = corner
    if not (math.isclose(abs(x), hx, abs_tol=1e-9) and math.isclose(abs(y), hy, abs_tol=1e-9)):
        return None
    sx, sy = (1 if x > 0 else -1), (1 if y > 0 else -1)
    ending = [w for w, (_, e) in WALL_ENDS.items() if e == (sx, sy)][0]
    starting = [w for w, (s, _) in WALL_ENDS.items() if s == (sx, sy)][0]
    return ending, starting


@dataclass(frozen=True)
class Panel:
    """The part of a landmark on one wall: [d0, d1] metres from the wall's start.

    `at_start` / `at_end`: the panel runs from the wall's start / to its end (a corner
    panel); `extent` is its length along this wall."""

    landmark: int        # index in the world's landmarks
    name: str
    wall: str
    d0: float
    d1: float
    extent: float
    at_start: bool
    at_end: bool


def landmark_panels(world: dict) -> list:
    """Every landmark's panels (a corner landmark has two, a wall landmark one)."""
    hx, hy = half_extents(world["arena"])
    out = []
    for i, lm in enumerate(world.get("landmarks", [])):
        ext = float(lm["extent"])
        if "corner" in lm:
            walls = corner_walls(lm["corner"], hx, hy)
            if walls is None:
                continue     # refused by the loader; tolerated here for hand-made dicts
            ending, starting = walls
            length = wall_face(ending, hx, hy)[2]
            out.append(Panel(i, lm["name"], ending, length - ext, length, ext, False, True))
            out.append(Panel(i, lm["name"], starting, 0.0, ext, ext, True, False))
        else:
            wall = lm["wall"]
            centre = along_to_distance(wall, float(lm["at"]), hx, hy)
            length = wall_face(wall, hx, hy)[2]
            d0, d1 = centre - ext / 2.0, centre + ext / 2.0
            out.append(Panel(i, lm["name"], wall, d0, d1, ext, d0 <= 1e-9, d1 >= length - 1e-9))
    return out


def panels_by_wall(world: dict) -> dict:
    """{wall: [Panel, ...] sorted along the wall} for all four walls."""
    by = {w: [] for w in WALL_NAMES}
    for p in landmark_panels(world):
        by[p.wall].append(p)
    for ps in by.values():
        ps.sort(key=lambda p: p.d0)
    return by


# ---------------------------------------------------------------- boxes and distances

def box_corners(centre, size, yaw) -> list:
    """The four corners (counter-clockwise) of a box obstacle."""
    hx, hy = size[0] / 2.0, size[1] / 2.0
    c, s = math.cos(yaw), math.sin(yaw)
    return [(centre[0] + c * x - s * y, centre[1] + s * x + c * y)
            for x, y in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))]


def _point_segment(p, a, b) -> float:
    ex, ey = b[0] - a[0], b[1] - a[1]
    ee = ex * ex + ey * ey
    t = 0.0 if ee == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * ex + (p[1] - a[1]) * ey) / ee))
    return math.hypot(p[0] - a[0] - t * ex, p[1] - a[1] - t * ey)


def inside_polygon(p, poly) -> bool:
    """True if `p` lies inside (or on) the convex counter-clockwise polygon `poly`."""
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) < 0:
            return False
    return True


def point_polygon_distance(p, poly) -> float:
    """Distance from `p` to the convex polygon (0 inside; a polygon of no area is its outline)."""
    if _area(poly) > 0 and inside_polygon(p, poly):
        return 0.0
    return min(_point_segment(p, poly[i], poly[(i + 1) % len(poly)]) for i in range(len(poly)))


def polygon_distance(p, q) -> float:
    """Distance between two convex polygons (0 if they overlap); a polygon of no area (a
    start box of jitter 0 is a point) contains nothing."""
    if any(inside_polygon(v, q) for v in p if _area(q) > 0) or any(inside_polygon(v, p) for v in q if _area(p) > 0):
        return 0.0
    if _edges_cross(p, q):
        return 0.0
    return min(min(point_polygon_distance(v, q) for v in p), min(point_polygon_distance(v, p) for v in q))


def _area(poly) -> float:
    return abs(sum(a[0] * b[1] - b[0] * a[1] for a, b in zip(poly, poly[1:] + poly[:1]))) / 2.0


def _edges_cross(p, q) -> bool:
    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    for i in range(len(p)):
        a, b = p[i], p[(i + 1) % len(p)]
        for j in range(len(q)):
            c, d = q[j], q[(j + 1) % len(q)]
            if orient(a, b, c) * orient(a, b, d) < 0 and orient(c, d, a) * orient(c, d, b) < 0:
                return True
    return False


def square(cx, cy, half) -> list:
    """The axis-aligned square of half side `half` around (cx, cy), counter-clockwise."""
    return [(cx - half, cy - half), (cx + half, cy - half), (cx + half, cy + half), (cx - half, cy + half)]
