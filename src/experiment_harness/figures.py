"""The experiment figures: performance bars (paper Figures VI and IX), paths in the arena
(Figure V) and poses over time (Figure VIII)."""
from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Circle, Polygon, Rectangle  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from khepera_sim.arena import half_extents, landmark_panels, wall_point  # noqa: E402


def performance_bars(summary: dict, path: str, ylabel: str) -> None:
    """Means with standard-deviation error bars, measured beside the paper's."""
    entries = summary["strategies"]
    names = [e["name"].replace("_", "\n") for e in entries]
    xs = range(len(entries))
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.bar([x - 0.2 for x in xs], [e["mean"] for e in entries], 0.4,
           yerr=[e["std"] for e in entries], capsize=4, label="measured", color="#4c72b0")
    papers = [e["paper"] for e in entries]
    if all(papers):
        ax.bar([x + 0.2 for x in xs], [p["mean"] for p in papers], 0.4,
               yerr=[p["std"] for p in papers], capsize=4, label="paper", color="#bbbbbb")
    ax.set_xticks(list(xs))
    ax.set_xticklabels(names, fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(f"{summary['tree']}: {summary['metric']} (n = {entries[0]['n'] if entries else 0} per strategy)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def kaplan_meier(summary: dict, path: str, xlabel: str) -> None:
    """Kaplan-Meier survival curves, one per strategy; a tick marks each censored trial."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for e in summary["strategies"]:
        km = e.get("kaplan_meier")
        if not km or not km["times"]:
            continue
        end = max(e["values"]) if e["values"] else km["times"][-1]
        xs, ys = km["times"] + [end], km["survival"] + [km["survival"][-1]]
        line, = ax.step(xs, ys, where="post", label=e["name"].replace("_", " "))
        cens = [v for v, c in zip(e["values"], e["censored_trials"]) if c]
        level = {x: y for x, y in zip(km["times"], km["survival"])}
        ax.plot(cens, [_survival_at(level, v) for v in cens], "|", ms=10, color=line.get_color())
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction surviving")
    n = summary["strategies"][0]["n"] if summary["strategies"] else 0
    ax.set_title(f"{summary['tree']}: Kaplan-Meier survival (n = {n} per strategy, | = censored)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _survival_at(steps: dict, t: float) -> float:
    """The step function's value at t (the last step at or before t)."""
    return min((y for x, y in steps.items() if x <= t), default=1.0)


def draw_arena(ax, world: dict) -> None:
    """Walls, landmark panels, feeder and obstacles of a world description."""
    hx, hy = half_extents(world["arena"])
    ax.add_patch(Rectangle((-hx, -hy), 2 * hx, 2 * hy, fill=False, lw=2, ec="0.4"))
    for p in landmark_panels(world):
        colour = [c / 255 for c in world["landmarks"][p.landmark]["colour"]]
        (x0, y0), (x1, y1) = wall_point(p.wall, p.d0, hx, hy), wall_point(p.wall, p.d1, hx, hy)
        ax.plot([x0, x1], [y0, y1], color=colour, lw=5, solid_capstyle="butt")
    f = world["feeder"]
    ax.add_patch(Circle(f["position"], f["radius"], color=[c / 255 for c in f["colour_full"]]))
    for ob in world["obstacles"]:
        (x, y), (w, h), yaw = ob["centre"], ob["size"], ob["yaw"]
        c, s = math.cos(yaw), math.sin(yaw)
        corners = [(x + c * dx - s * dy, y + s * dx + c * dy)
                   for dx, dy in ((-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2))]
        ax.add_patch(Polygon(corners, closed=True, color="0.75"))
    ax.set_xlim(-hx - 0.05, hx + 0.05)
    ax.set_ylim(-hy - 0.05, hy + 0.05)
    ax.set_aspect("equal")


def paths(world: dict, tracks: dict, path: str, title: str) -> None:
    """One typical path per strategy: tracks = label -> list of (x, y)."""
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    draw_arena(ax, world)
    styles = [":", "--", "-", "-"]
    widths = [1.2, 1.2, 1.0, 2.2]
    for i, (label, xy) in enumerate(tracks.items()):
        if not xy:
            continue
        xs, ys = zip(*xy)
        ax.plot(xs, ys, styles[i % 4], lw=widths[i % 4], label=label.replace("_", " "))
        ax.plot(xs[0], ys[0], "o", ms=4, color=ax.lines[-1].get_color())
    ax.set_xlabel("x [m] (east)")
    ax.set_ylabel("y [m] (north)")
    ax.set_title(title)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def poses_over_time(traces: dict, path: str, title: str) -> None:
    """Figure VIII: x, y and heading (0 = north, as in the paper) of each robot over time.

    traces: label -> list of (t, x, y, yaw_rep103).
    """
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, (label, rows) in enumerate(traces.items()):
        if not rows:
            continue
        t, x, y, yaw = zip(*rows)
        heading = [(math.pi / 2 - a + math.pi) % (2 * math.pi) - math.pi for a in yaw]  # 0 = north, clockwise
        style = "-" if i == 0 else "--"
        axes[0].plot(t, x, style, label=label)
        axes[1].plot(t, y, style, label=label)
        axes[2].plot(t, heading, style, label=label)
    axes[0].set_ylabel("x [m]")
    axes[1].set_ylabel("y [m]")
    axes[2].set_ylabel("heading [rad]\n(0 = north)")
    axes[2].set_xlabel("time [s]")
    axes[0].legend(fontsize=8)
    axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def worlds_steps(doc: dict, path: str) -> None:
    """Across worlds (worlds.json): per step of the tree, in how many worlds it holds at
    each level (bars), and each world's confidence (dots; crosses at 0 for undefined)."""
    steps = doc["steps"]
    labels = [r["strategy"].replace("_", "\n") for r in steps]
    xs = list(range(len(steps)))
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.5))
    width = 0.8 / len(doc["levels"])
    for i, level in enumerate(doc["levels"]):
        key = f"holds_{round(100 * level)}"
        left.bar([x - 0.4 + width * (i + 0.5) for x in xs], [r[key] for r in steps], width,
                 label=f"holds at {100 * level:g}%")
    left.axhline(len(doc["worlds"]), color="0.5", lw=0.8, ls=":")
    left.set_ylim(0, len(doc["worlds"]) + 0.3)
    left.yaxis.set_major_locator(MaxNLocator(integer=True))
    left.set_xticks(xs)
    left.set_xticklabels(labels, fontsize=7)
    left.set_ylabel(f"worlds (of {len(doc['worlds'])})")
    left.set_title("steps that hold (one-sided t-test vs predecessor)", fontsize=9)
    left.legend(fontsize=8)
    for x, r in zip(xs, steps):
        defined = [c for c in r["confidence"] if c is not None]
        right.plot([x] * len(defined), defined, "o", ms=4, alpha=0.6, color="#4c72b0")
        undefined = len(r["confidence"]) - len(defined)
        right.plot([x] * undefined, [0.0] * undefined, "x", ms=6, color="#c44e52")
    for level in doc["levels"]:
        right.axhline(level, color="0.5", lw=0.8, ls="--")
    right.set_xticks(xs)
    right.set_xticklabels(labels, fontsize=7)
    right.set_ylim(-0.05, 1.05)
    right.set_ylabel("confidence per world (x: undefined)")
    right.set_title(f"{doc['tree']}: {doc['metric']} across {len(doc['worlds'])} worlds", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
