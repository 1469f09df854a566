"""Drawings of strategy trees (the paper's tree diagrams) with matplotlib, no graphviz needed."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyBboxPatch  # noqa: E402

from .tree import StrategyTree  # noqa: E402


def _levels(tree: StrategyTree) -> dict[str, int]:
    """Height of each strategy above the leaves (a leaf is 0)."""
    level: dict[str, int] = {}
    for s in tree.strategies:  # bottom-up order: supporters come first
        level[s.name] = 1 + max((level[p] for p in s.supporting), default=-1)
    return level


def draw_tree(tree: StrategyTree, path: str) -> None:
    """Draw the tree, root at the top, each strategy with its layers and metric figure."""
    level = _levels(tree)
    rows: dict[int, list[str]] = {}
    for s in tree.strategies:
        rows.setdefault(level[s.name], []).append(s.name)
    height = max(rows) + 1
    pos = {}
    for lv, names in rows.items():
        for i, name in enumerate(names):
            pos[name] = ((i + 1) / (len(names) + 1), (lv + 0.5) / height)
    fig, ax = plt.subplots(figsize=(9, 2.2 * height))
    ax.set_axis_off()
    for s in tree.strategies:
        for sup in s.supporting:
            (x0, y0), (x1, y1) = pos[s.name], pos[sup]
            ax.annotate("", xy=(x1, y1 + 0.06), xytext=(x0, y0 - 0.06),
                        arrowprops=dict(arrowstyle="-|>", color="0.3"))
    for s in tree.strategies:
        x, y = pos[s.name]
        paper = tree.paper.get(s.name)
        label = s.name.replace("_", " ")
        layers = ", ".join(layer.name.replace("_", " ") for layer in s.layers)
        text = f"{label}\nlayers: {layers}"
        if paper:
            text += f"\npaper: {paper[0]} +/- {paper[1]}"
        ax.add_patch(FancyBboxPatch((x - 0.2, y - 0.06), 0.4, 0.12, boxstyle="round,pad=0.01",
                                    fc="#e8eef7" if s is not tree.root else "#f7e8d0", ec="0.2"))
        ax.text(x, y, text, ha="center", va="center", fontsize=7.5)
    ax.set_title(f"{tree.name} strategy tree - metric: {tree.metric} ({tree.unit_for()})", fontsize=10)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
