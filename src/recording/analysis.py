"""Offline analysis of a recorded run, from the bag alone (issue 6).

:func:`analyze` (what ``scripts/analyze.py DIR [--out OUT]`` calls) writes into ``out``:

- ``trajectory.png``: every robot's path in the arena (walls, feeder, obstacles and
  landmarks from the world config stored in the bag's run metadata, when present),
  feedings marked
- ``energy.png``: energy (BatteryState.charge) over sim time, feedings and deaths marked
- ``drive_timeline.png``: which drive (and competence) was in control, per tick
- ``activation_raster.png``: activation level of every schema, per tick
- ``pose.csv``, ``energy.csv``, ``events.csv``
- ``metrics.json``: per trial (``/sim/trial``): feedings per robot in the first 120 s
  (``tick - start_tick < 120 s / 64 ms``), the weak robot's survival time (its death
  event, else censored at the trial's last tick) and the trial's length; see
  :func:`trial_metrics`.

Every time is a tick (``round(stamp_ns / 64e6)``, 64 ms), taken from the messages'
stamps and JSON ``tick`` fields, not from the bag's log times.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from khepera_sim.arena import half_extents, landmark_panels, wall_point

from .bagreader import TICK_S, load_run

FEEDING_WINDOW_S = 120.0


def _mpl():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


# ---------------------------------------------------------------------------- metrics
def trial_windows(run):
    """[(trial dict, start_tick, end_tick)] in order; end = the tick before the next
    trial's start, the trial's ``trial_end`` event, or the last tick of the bag."""
    trials = sorted({t.get("start_tick"): t for t in run.trials
                     if isinstance(t.get("start_tick"), int)}.values(),
                    key=lambda t: t["start_tick"])
    if not trials:
        if run.first_tick is None:
            return []
        trials = [{"trial": None, "seed": None, "start_tick": run.first_tick,
                   "robots": run.robots, "inferred": True}]
    windows = []
    for i, trial in enumerate(trials):
        start = trial["start_tick"]
        end = trials[i + 1]["start_tick"] - 1 if i + 1 < len(trials) else run.last_tick
        ends = [int(e["tick"]) for e in run.events if e.get("type") == "trial_end"
                and isinstance(e.get("tick"), (int, float)) and start <= e["tick"]
                and (end is None or e["tick"] <= end)]
        if ends:
            end = min(ends)
        windows.append((trial, start, end if end is not None else start))
    return windows


def _event_tick(ev, start):
    if isinstance(ev.get("tick"), (int, float)):
        return int(ev["tick"])
    if isinstance(ev.get("time"), (int, float)):
        return start + int(round(ev["time"] / TICK_S))
    return None


def _strengths(run):
    """{robot: strength} from the injury topic (z), else from the world config."""
    out = {r: float(v["strength"][0]) for r, v in run.injury.items() if len(v["ticks"])}
    if out:
        return out
    for robot in _world(run).get("robots") or []:
        if isinstance(robot, dict) and "name" in robot and "strength" in robot:
            out[robot["name"]] = float(robot["strength"])
    return out


def trial_metrics(run, window_s=FEEDING_WINDOW_S):
    """Metrics of each trial of ``run`` (a :class:`recording.bagreader.Run`)."""
    window_ticks = int(round(window_s / TICK_S))
    out = []
    for trial, start, end in trial_windows(run):
        robots = list(trial.get("robots") or run.robots)
        feed, feed_all, deaths = {r: 0 for r in robots}, {r: 0 for r in robots}, {}
        for ev in run.events:
            k = _event_tick(ev, start)
            if k is None or k < start or k > end:
                continue
            robot = ev.get("robot")
            if ev.get("type") == "feeding":
                feed_all[robot] = feed_all.get(robot, 0) + 1
                if k - start < window_ticks:
                    feed[robot] = feed.get(robot, 0) + 1
            elif ev.get("type") == "death" and robot not in deaths:
                deaths[robot] = round((k - start) * TICK_S, 6)
        duration = round((end - start) * TICK_S, 6)      # time of the last tick
        entry = {
            "trial": trial.get("trial"), "seed": trial.get("seed"), "start_tick": start,
            "end_tick": end, "duration_s": duration, "robots": robots,
            "feedings_first_120s": feed, "feedings_total": feed_all,
            "window_complete": end - start + 1 >= window_ticks,
            "deaths_s": deaths,
        }
        if trial.get("inferred"):
            entry["trial_inferred"] = True
        strengths = {r: s for r, s in _strengths(run).items() if r in robots}
        if len(robots) >= 2 and strengths:
            weak = min(strengths, key=strengths.get)
            entry["weak_robot"] = weak
            if weak in deaths:
                entry["survival_time_s"], entry["censored"] = deaths[weak], False
            else:
                entry["survival_time_s"], entry["censored"] = duration, True
        out.append(entry)
    return out


# ------------------------------------------------------------------------------ plots
def _world(run):
    """The world config (dict with 'arena', ...) stored in the run metadata, if any."""
    import yaml
    cfg = run.run_config or {}
    for text in (cfg.get("config_files") or {}).values():
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError:
            continue
        if isinstance(data, dict) and "arena" in data:
            return data
    return {}


def plot_trajectory(run, path):
    plt = _mpl()
    world = _world(run)
    hx, hy = half_extents(world.get("arena") or {"size": 1.5})
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.add_patch(plt.Rectangle((-hx, -hy), 2 * hx, 2 * hy, fill=False, lw=2,
                               color="0.4"))
    for p in landmark_panels(world) if world.get("arena") else []:
        c = np.array(world["landmarks"][p.landmark].get("colour", [0, 0, 0])) / 255
        (x0, y0), (x1, y1) = wall_point(p.wall, p.d0, hx, hy), wall_point(p.wall, p.d1, hx, hy)
        ax.plot([x0, x1], [y0, y1], color=c, lw=6)
    feeder = world.get("feeder")
    if feeder:
        ax.add_patch(plt.Circle(feeder["position"], feeder.get("radius", 0.03),
                                color=np.array(feeder.get("colour_full", [30, 210, 60])) / 255,
                                label="feeder"))
    for ob in world.get("obstacles") or []:
        w, h = ob["size"]
        cx, cy = ob["centre"]
        yaw = float(ob.get("yaw", 0.0))
        corners = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
        rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        ax.add_patch(plt.Polygon(corners @ rot.T + [cx, cy], color="0.75"))
    for robot, p in sorted(run.pose.items()):
        line, = ax.plot(p["x"], p["y"], lw=1, label=robot)
        if len(p["x"]):
            ax.plot(p["x"][0], p["y"][0], "o", color=line.get_color())
            ax.plot(p["x"][-1], p["y"][-1], "s", color=line.get_color())
            fed = [e["tick"] for e in run.events if e.get("type") == "feeding"
                   and e.get("robot") == robot and isinstance(e.get("tick"), (int, float))]
            idx = np.searchsorted(p["ticks"], fed).clip(0, len(p["ticks"]) - 1)
            if len(fed):
                ax.plot(p["x"][idx], p["y"][idx], "*", ms=12, color=line.get_color())
    ax.set_xlim(-hx - 0.05, hx + 0.05)
    ax.set_ylim(-hy - 0.05, hy + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (east)")
    ax.set_ylabel("y [m] (north)")
    ax.set_title("trajectories (o start, s end, * feeding)")
    ax.legend(loc="upper right", fontsize=8)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _trial_lines(ax, run):
    for _trial, start, _end in trial_windows(run):
        ax.axvline(start * TICK_S, color="0.5", ls=":", lw=1)


def plot_energy(run, path):
    plt = _mpl()
    fig, ax = plt.subplots(figsize=(9, 4))
    colours = {}
    for robot, e in sorted(run.energy.items()):
        line, = ax.plot(e["ticks"] * TICK_S, e["charge"], lw=1, label=robot)
        colours[robot] = line.get_color()
    for ev in run.events:
        if not isinstance(ev.get("tick"), (int, float)):
            continue
        if ev.get("type") == "feeding":
            ax.axvline(ev["tick"] * TICK_S, color=colours.get(ev.get("robot"), "g"), alpha=0.6,
                       lw=1)
        elif ev.get("type") == "death":
            ax.plot(ev["tick"] * TICK_S, 0, "x", ms=10, color=colours.get(ev.get("robot"), "k"))
    _trial_lines(ax, run)
    ax.set_xlabel("sim time [s] (vertical lines: feedings; dotted: trial starts; x: death)")
    ax.set_ylabel("energy (charge)")
    ax.set_ylim(-0.05, 2.1)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_drive_timeline(run, path):
    plt = _mpl()
    robots = sorted(run.drive) or ["(none)"]
    fig, axes = plt.subplots(len(robots), 1, figsize=(9, 1.2 + 1.0 * len(robots)),
                             squeeze=False)
    cmap = plt.get_cmap("tab10")
    for ax, robot in zip(axes[:, 0], robots):
        rows = sorted(run.drive.get(robot, []))
        drives = sorted({d for _, d, _ in rows if d is not None})
        colour = {d: cmap(i % 10) for i, d in enumerate(drives)}
        # run-length segments of (drive) over consecutive ticks
        seg_start = None
        for i, (k, d, _c) in enumerate(rows):
            nxt = rows[i + 1] if i + 1 < len(rows) else None
            if seg_start is None:
                seg_start = k
            if nxt is None or nxt[1] != d or nxt[0] != k + 1:
                if d is not None:
                    ax.broken_barh([(seg_start * TICK_S, (k + 1 - seg_start) * TICK_S)],
                                   (0, 1), color=colour[d])
                seg_start = None
        ax.set_yticks([])
        ax.set_ylabel(robot, rotation=0, ha="right", va="center")
        handles = [plt.Rectangle((0, 0), 1, 1, color=colour[d]) for d in drives]
        if handles:
            ax.legend(handles, drives, loc="upper right", fontsize=7, ncol=len(drives))
        _trial_lines(ax, run)
    axes[-1, 0].set_xlabel("sim time [s]")
    axes[0, 0].set_title("drive in control")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_activation_raster(run, path):
    plt = _mpl()
    rows = [(r, s) for r in sorted(run.activation) for s in sorted(run.activation[r])]
    fig, ax = plt.subplots(figsize=(9, 1.0 + 0.3 * max(1, len(rows))))
    if rows:
        lo = min(int(run.activation[r][s]["ticks"].min()) for r, s in rows)
        hi = max(int(run.activation[r][s]["ticks"].max()) for r, s in rows)
        img = np.full((len(rows), hi - lo + 1), np.nan)
        for i, (r, s) in enumerate(rows):
            a = run.activation[r][s]
            img[i, a["ticks"] - lo] = a["levels"]
        im = ax.imshow(img, aspect="auto", interpolation="nearest", cmap="viridis",
                       extent=(lo * TICK_S, (hi + 1) * TICK_S, len(rows) - 0.5, -0.5))
        fig.colorbar(im, ax=ax, label="activation level")
        ax.set_yticks(range(len(rows)))
        ax.set_yticklabels([f"{r}/{s}" for r, s in rows], fontsize=7)
    ax.set_xlabel("sim time [s]")
    ax.set_title("schema activation")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# -------------------------------------------------------------------------------- CSV
def export_csv(run, out):
    out = Path(out)
    with open(out / "pose.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["robot", "tick", "time_s", "x", "y", "yaw"])
        for robot, p in sorted(run.pose.items()):
            for k, x, y, yaw in zip(p["ticks"], p["x"], p["y"], p["yaw"]):
                w.writerow([robot, int(k), round(k * TICK_S, 6), x, y, yaw])
    with open(out / "energy.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["robot", "tick", "time_s", "charge", "present"])
        for robot, e in sorted(run.energy.items()):
            for k, c, alive in zip(e["ticks"], e["charge"], e["present"]):
                w.writerow([robot, int(k), round(k * TICK_S, 6), c, int(alive)])
    with open(out / "events.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["tick", "time_s", "type", "robot", "json"])
        for ev in run.events:
            w.writerow([ev.get("tick"), ev.get("time"), ev.get("type"), ev.get("robot"),
                        json.dumps(ev, sort_keys=True)])


def analyze(bag, out=None):
    """Plots, CSVs and metrics.json of ``bag`` into ``out`` (default ``<bag>/analysis``).
    Returns the metrics dict."""
    bag = Path(bag)
    out = Path(out) if out else bag / "analysis"
    out.mkdir(parents=True, exist_ok=True)
    run = load_run(bag)
    metrics = {
        "bag": str(bag),
        "robots": run.robots,
        "ticks": [run.first_tick, run.last_tick],
        "tick_s": TICK_S,
        "message_counts": dict(sorted(run.counts.items())),
        "trials": trial_metrics(run),
        "run_config": {k: v for k, v in (run.run_config or {}).items() if k != "config_files"},
    }
    if run.malformed:
        metrics["malformed_json"] = run.malformed
    plot_trajectory(run, out / "trajectory.png")
    plot_energy(run, out / "energy.png")
    plot_drive_timeline(run, out / "drive_timeline.png")
    plot_activation_raster(run, out / "activation_raster.png")
    export_csv(run, out)
    with open(out / "metrics.json", "w") as f:
        json.dump(metrics, f, indent=2, sort_keys=True)
    return metrics
