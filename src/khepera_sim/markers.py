"""visualization_msgs markers of the arena for RViz (/sim/markers)."""
from __future__ import annotations

import math

from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

from .arena import half_extents, landmark_panels, wall_point

_HEIGHT = 0.05  # [m] drawn height of walls and objects (display only)


def _colour(marker, rgb, alpha=1.0):
    marker.color.r, marker.color.g, marker.color.b = (c / 255.0 for c in rgb)
    marker.color.a = alpha


def _marker(ns, ident, kind, x, y, yaw, sx, sy, rgb, stamp):
    m = Marker()
    m.header.frame_id = "arena"
    m.header.stamp = stamp
    m.ns, m.id, m.type, m.action = ns, ident, kind, Marker.ADD
    m.pose.position.x, m.pose.position.y, m.pose.position.z = float(x), float(y), _HEIGHT / 2
    m.pose.orientation.z, m.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    m.scale.x, m.scale.y, m.scale.z = float(sx), float(sy), _HEIGHT
    _colour(m, rgb)
    return m


def build_markers(world, stamp, static: bool = True, scenery=None) -> MarkerArray:
    """Markers for walls, landmark panels, feeder (full/empty colour), obstacles and live
    robots; ``static=False``: only those that change (feeder, robots). Markers stay in
    RViz until replaced, so the scenery need not come every time. ``scenery``: the
    scenery's markers made before (``build_scenery``; they do not change in a trial)."""
    wc = world.wcfg
    out = MarkerArray()
    f = wc["feeder"]
    if static:
        out.markers.extend(build_scenery(world, stamp) if scenery is None else scenery)
    out.markers.append(_marker("feeder", 0, Marker.CYLINDER, *f["position"], 0.0, 2 * f["radius"], 2 * f["radius"],
                               f["colour_full"] if world.feeder.full else f["colour_empty"], stamp))
    _robots(out, world, stamp)
    return out


def build_scenery(world, stamp) -> list:
    """The markers of walls, landmark panels and obstacles."""
    out = MarkerArray()
    _scenery(out, world.wcfg, stamp)
    return list(out.markers)


def _scenery(out, wc, stamp):
    (hx, hy), th = half_extents(wc["arena"]), wc["arena"]["wall_thickness"]
    walls = [(0, hy + th / 2, 2 * hx + 2 * th, th), (0, -hy - th / 2, 2 * hx + 2 * th, th),
             (hx + th / 2, 0, th, 2 * hy), (-hx - th / 2, 0, th, 2 * hy)]
    for i, (x, y, sx, sy) in enumerate(walls):
        out.markers.append(_marker("arena", i, Marker.CUBE, x, y, 0.0, sx, sy, wc["arena"]["wall_colour"], stamp))
    for i, p in enumerate(landmark_panels(wc)):
        # Each panel (a corner landmark has one on each of its walls) just inside the face.
        x, y = wall_point(p.wall, (p.d0 + p.d1) / 2, hx, hy)
        inward = {"north": (0, -1), "south": (0, 1), "east": (-1, 0), "west": (1, 0)}[p.wall]
        length = p.d1 - p.d0
        sx, sy = (length, 0.004) if p.wall in ("north", "south") else (0.004, length)
        out.markers.append(_marker("landmarks", i, Marker.CUBE, x + 0.002 * inward[0], y + 0.002 * inward[1], 0.0,
                                   sx, sy, wc["landmarks"][p.landmark]["colour"], stamp))
    for i, ob in enumerate(wc["obstacles"]):
        out.markers.append(_marker("obstacles", i, Marker.CUBE, *ob["centre"], ob["yaw"], *ob["size"], ob["colour"], stamp))


def _robots(out, world, stamp):
    for i, name in enumerate(world.names):
        robot = world.robots[i]
        m = _marker("robots", i, Marker.CYLINDER, *robot.pose, 2 * robot.radius, 2 * robot.radius,
                    [int(c) for c in robot.colour], stamp)
        if not robot.alive:
            m.action = Marker.DELETE
        out.markers.append(m)
        arrow = _marker("robot_heading", i, Marker.ARROW, 0, 0, 0, 0.01, 0.01, [0, 0, 0], stamp)
        x, y, yaw = robot.pose
        arrow.pose.orientation.z, arrow.pose.orientation.w = 0.0, 1.0
        arrow.scale.z = 0.015  # head length
        arrow.points = [Point(x=x, y=y, z=_HEIGHT), Point(x=x + 1.5 * robot.radius * math.cos(yaw),
                                                          y=y + 1.5 * robot.radius * math.sin(yaw), z=_HEIGHT)]
        arrow.pose.position.z = 0.0
        if not robot.alive:
            arrow.action = Marker.DELETE
        out.markers.append(arrow)
