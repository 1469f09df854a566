"""Showing a composed graph: an ASCII description and a PNG drawing in the paper's notation.

Figures II/IV/VII of the paper: drive = hexagon, sensor/actuator = rounded box,
sense/competence = square box, memory = box with a double border, inhibition = a line
ending in a circle; schemas shared between layers are grey.
"""
from typing import Optional

KIND_ORDER = ("sensor", "sense", "memory", "drive", "competence", "actuator")


def describe(graph) -> str:
    """Layers with their drive, owned schemas and suppressions; shared schemas; every edge."""
    lines = [f"graph {graph.robot}: {graph.schema_count()} schemas, {len(graph.layers)} layers"]
    for layer in graph.layers.values():
        sup = graph.suppresses(layer.drive) if layer.drive in graph.schemas else []
        lines.append(f"  layer {layer.name}: drive {layer.drive}"
                     + (f", suppresses {', '.join(sup)}" if sup else ""))
        for name in layer.schemas:
            lines.append(f"    owns {graph.kind(name):10s} {name}")
    shared = [n for n in graph.schemas if graph.owner(n) is None]
    if shared:
        lines.append("  shared: " + ", ".join(f"{n} ({graph.kind(n)})" for n in shared))
    lines.append("  schemas:")
    for name in graph.topological():
        s = graph.schemas[name]
        owner = graph.owner(name) or "shared"
        lines.append(f"    {graph.kind(name):10s} {name:24s} threshold {s.threshold:g}  [{owner}]"
                     f"  {type(s).__module__}.{type(s).__qualname__}")
    lines.append("  activation:")
    for src, dst, w in graph.edges:
        lines.append(f"    {src} -> {dst}" + (f" (weight {w:g})" if w != 1.0 else ""))
    if graph.requests:
        lines.append("  percepts (requester <- provider):")
        for req, prov in graph.requests:
            note = " [memory, previous tick]" if graph.kind(prov) == "memory" and not graph.precedes(prov, req) else ""
            lines.append(f"    {req} <- {prov}{note}")
    sinks = graph.sinks()
    lines.append("  sinks (the actuator waits for them): " + ", ".join(sinks))
    return "\n".join(lines)


def layout(graph) -> dict:
    """name -> (x, y): rows by activation depth (sensors at the bottom), spread per row."""
    depth = {}
    for name in graph.topological():
        srcs = [s for s in graph.sources(name) if s in depth]
        depth[name] = 1 + max((depth[s] for s in srcs), default=-1)
    for name in graph.names("actuator"):           # actuators on the top row
        depth[name] = max(depth.values(), default=0) + (0 if depth[name] == max(depth.values()) else 0)
    rows = {}
    for name in graph.topological():
        rows.setdefault(depth[name], []).append(name)
    pos = {}
    for d, names in rows.items():
        for i, name in enumerate(names):
            pos[name] = ((i + 0.5) / len(names) * max(6, len(names) * 1.6), d * 1.4)
    return pos


def draw(graph, path: str, title: Optional[str] = None) -> str:
    """Draw ``graph`` to ``path`` (PNG) with matplotlib (Agg backend); returns the path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyBboxPatch, RegularPolygon, Rectangle

    pos = layout(graph)
    layer_names = list(graph.layers)
    cmap = plt.get_cmap("tab10")
    colour = {}
    for name in graph.schemas:
        owner = graph.owner(name)
        colour[name] = "0.82" if owner is None else cmap(layer_names.index(owner) % 10)
    width = max(x for x, _ in pos.values()) + 1.5 if pos else 4
    height = max(y for _, y in pos.values()) + 1.5 if pos else 4
    fig, ax = plt.subplots(figsize=(max(6, width * 1.3), max(4, height * 1.1)))
    w, h = 1.3, 0.5
    for name, (x, y) in pos.items():
        kind = graph.kind(name)
        face = colour[name]
        if kind == "drive":
            patch = RegularPolygon((x, y), 6, radius=0.45, orientation=0.5236, facecolor=face, edgecolor="k")
        elif kind in ("sensor", "actuator"):
            patch = FancyBboxPatch((x - w / 2, y - h / 2), w, h, boxstyle="round,pad=0.02,rounding_size=0.2",
                                   facecolor=face, edgecolor="k")
        elif kind == "memory":
            patch = Rectangle((x - w / 2, y - h / 2), w, h, facecolor=face, edgecolor="k", linewidth=3)
        else:
            patch = Rectangle((x - w / 2, y - h / 2), w, h, facecolor=face, edgecolor="k")
        patch.set_zorder(3)
        ax.add_patch(patch)
        ax.text(x, y, name.replace("_", "\n", 1) if len(name) > 14 else name, ha="center", va="center", fontsize=7, zorder=4)
    labelled = {(r, p) for r, p in graph.requests}
    for src, dst, weight in graph.edges:
        (x0, y0), (x1, y1) = pos[src], pos[dst]
        ax.annotate("", xy=(x1, y1 - h / 2), xytext=(x0, y0 + h / 2),
                    arrowprops=dict(arrowstyle="->", color="k", lw=1))
        if (dst, src) in labelled:
            ax.text((x0 + x1) / 2, (y0 + y1) / 2, "percept", fontsize=6, color="0.3")
    for req, prov in graph.requests:
        if prov not in graph.sources(req):
            (x0, y0), (x1, y1) = pos[prov], pos[req]
            ax.annotate("", xy=(x1, y1), xytext=(x0, y0),
                        arrowprops=dict(arrowstyle="->", color="0.5", lw=1, linestyle="--"))
    for drive in graph.names("drive"):
        for target in graph.suppresses(drive):
            (x0, y0), (x1, y1) = pos[drive], pos[target]
            ax.plot([x0, x1], [y0, y1], color="firebrick", lw=1.5)
            ax.plot([x1], [y1 + 0.45 if y1 < y0 else y1 - 0.45], marker="o", color="firebrick", markersize=7)
    for i, lname in enumerate(layer_names):
        ax.plot([], [], "s", color=cmap(i % 10), label=lname)
    ax.plot([], [], "s", color="0.82", label="shared")
    ax.legend(loc="upper left", fontsize=7, frameon=False)
    ax.set_xlim(-1, width)
    ax.set_ylim(-1, height)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(title or f"schema graph of {graph.robot}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
