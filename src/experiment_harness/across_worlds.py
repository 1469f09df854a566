"""Evaluation across worlds: the same tree, strategy by strategy, in every world of a
directory, and for each step of the tree (strategy vs predecessor) in how many worlds it
holds at each confidence level (one-sided), with the means pooled over all worlds.

evaluate.py --worlds DIR writes each world's own outputs in DIR-named subfolders of --out
and, from their summaries, worlds.json, worlds.md and worlds.png.
"""
from __future__ import annotations

import glob
import os

import numpy as np

from strategy_trees.viability import holds, percent_down

from .runconfig import ConfigError

LEVELS = (0.95, 0.99)


def world_files(directory: str) -> list[str]:
    """The world files of a directory: every *.yaml in it, sorted by name."""
    if not os.path.isdir(directory):
        raise ConfigError(f"--worlds {directory}: not a directory")
    files = sorted(glob.glob(os.path.join(directory, "*.yaml")))
    if not files:
        raise ConfigError(f"--worlds {directory}: no world files (*.yaml) in it")
    return files


def world_name(path: str) -> str:
    """A world's name, and its subfolder under --out: the file name without .yaml."""
    return os.path.splitext(os.path.basename(path))[0]


def _level_key(prefix: str, level: float) -> str:
    return f"{prefix}holds_{round(100 * level)}"


def step_row(name: str, pred: str, per_world: list[dict], pooled: dict) -> dict:
    """One step of the tree across worlds: the worlds where it holds per level (t-test,
    and log-rank for survival times), the undefined ones, and the pooled means."""
    tests = [e["vs_predecessor"] for e in per_world]
    row = {"strategy": name, "predecessor": pred, "worlds": len(per_world),
           "confidence": [t["confidence"] if t else None for t in tests],
           "undefined": sum(1 for t in tests if holds(t, 0.0) is None)}
    for level in LEVELS:
        row[_level_key("", level)] = sum(1 for t in tests if holds(t, level))
    if any("logrank_vs_predecessor" in e for e in per_world):
        ranks = [e.get("logrank_vs_predecessor") for e in per_world]
        row["logrank_confidence"] = [r["confidence"] if r else None for r in ranks]
        row["logrank_undefined"] = sum(1 for r in ranks if holds(r, 0.0) is None)
        for level in LEVELS:
            row[_level_key("logrank_", level)] = sum(1 for r in ranks if holds(r, level))
    row["pooled_mean"] = pooled[name]["mean"]
    row["pooled_predecessor_mean"] = pooled[pred]["mean"]
    return row


def pooled_means(names, summaries) -> dict:
    """strategy -> n, mean and sample std over the trials of every world."""
    out = {}
    for name in names:
        values = [v for s in summaries for e in s["strategies"] if e["name"] == name for v in e["values"]]
        if values:
            out[name] = {"name": name, "n": len(values), "mean": float(np.mean(values)),
                         "std": float(np.std(values, ddof=1)) if len(values) > 1 else 0.0}
    return out


def document(tree, worlds: list[tuple[str, str, dict]]) -> dict:
    """worlds.json: worlds = [(name, world file, that world's summary.json document)]."""
    summaries = [s for _, _, s in worlds]
    names = [n for n in tree.names() if any(e["name"] == n for s in summaries for e in s["strategies"])]
    pooled = pooled_means(names, summaries)
    steps = []
    for name in names:
        pred = tree.predecessor(name)
        if pred not in pooled:
            continue
        per_world = [e for s in summaries for e in s["strategies"] if e["name"] == name and e["vs_predecessor"]]
        steps.append(step_row(name, pred, per_world, pooled))
    first = summaries[0]
    return {
        "tree": first["tree"], "metric": first["metric"], "unit": first["unit"], "levels": list(LEVELS),
        "worlds": [{"name": n, "file": f, "strategies": [
            {k: e.get(k) for k in ("name", "n", "mean", "std", "vs_predecessor", "logrank_vs_predecessor")
             if k in e} for e in s["strategies"]]} for n, f, s in worlds],
        "steps": steps,
        "pooled": [pooled[n] for n in names],
    }


def markdown(doc: dict) -> str:
    """worlds.md: per step, the worlds where it holds; per world, each step's confidence."""
    n = len(doc["worlds"])
    survival = any("logrank_confidence" in r for r in doc["steps"])
    levels = " | ".join(f"holds at {percent_down(lv)}" for lv in doc["levels"])
    head = f"| step | {levels} | undefined | pooled mean (predecessor) |"
    rule = "|---|" + "---|" * (len(doc["levels"]) + 2)
    if survival:
        head += " " + " | ".join(f"log-rank holds at {percent_down(lv)}" for lv in doc["levels"]) + " |"
        rule += "---|" * len(doc["levels"])
    lines = [f"# {doc['tree']} across {n} worlds: {doc['metric']} ({doc['unit']})", "",
             "Worlds where each strategy beats its predecessor (one-sided t-test"
             + (", and log-rank" if survival else "") + "), out of the worlds compared.", "", head, rule]
    for r in doc["steps"]:
        cells = [f"{r[_level_key('', lv)]} / {r['worlds']}" for lv in doc["levels"]]
        line = (f"| {r['predecessor']} -> {r['strategy']} | " + " | ".join(cells)
                + f" | {r['undefined']} | {r['pooled_mean']:.2f} ({r['pooled_predecessor_mean']:.2f}) |")
        if survival:
            line += " " + " | ".join(f"{r[_level_key('logrank_', lv)]} / {r['worlds']}" for lv in doc["levels"]) + " |"
        lines.append(line)
    lines += ["", "Pooled over all worlds: " + ", ".join(
        f"{p['name']} {p['mean']:.2f} +/- {p['std']:.2f} (n = {p['n']})" for p in doc["pooled"]), ""]
    lines += ["| world | " + " | ".join(r["strategy"] for r in doc["steps"]) + " |",
              "|---|" + "---|" * len(doc["steps"])]
    for w in doc["worlds"]:
        by_name = {e["name"]: e for e in w["strategies"]}
        cells = [_world_cell(by_name.get(r["strategy"])) for r in doc["steps"]]
        lines.append(f"| {w['name']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _world_cell(entry: dict | None) -> str:
    if not entry or not entry.get("vs_predecessor"):
        return ""
    vs = entry["vs_predecessor"]
    conf = "n/a" if vs["confidence"] is None else percent_down(vs["confidence"])
    return f"{entry['mean']:.2f} ({conf})"
