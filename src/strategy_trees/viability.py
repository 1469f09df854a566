"""The viability test (paper section 3.2): each strategy against its predecessor.

Mean, standard deviation, a one-sided Welch t-test ("is the new strategy better?") and
the confidence level reached, next to the paper's own figures.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import stats


def welch_one_sided(new, old) -> dict:
    """One-sided Welch t-test of mean(new) > mean(old).

    Returns {"t", "p_one_sided", "confidence"}; with no variance in either sample the
    test is undefined and t/p are None (confidence 0).
    """
    new, old = np.asarray(new, float), np.asarray(old, float)
    if len(new) < 2 or len(old) < 2 or (new.std() == 0 and old.std() == 0):
        better = float(new.mean() > old.mean()) if len(new) and len(old) else 0.0
        return {"t": None, "p_one_sided": None if not better else 0.0, "confidence": better}
    result = stats.ttest_ind(new, old, equal_var=False, alternative="greater")
    t, p = float(result.statistic), float(result.pvalue)
    return {"t": t, "p_one_sided": p, "confidence": 1.0 - p}


def percent_down(confidence: float) -> str:
    """A confidence level as a percentage rounded down to 0.1: read against a threshold
    (the paper's 99%), 0.98950 must not show as 99.0%."""
    return f"{math.floor(1000 * confidence + 1e-9) / 10:.1f}%"


def summarize(tree, metric_values: dict, extra: dict | None = None, duration: float = 120.0) -> dict:
    """The summary.json document for a tree: one entry per strategy, bottom-up.

    metric_values: strategy -> list of per-trial values. extra: strategy -> dict merged
    into that strategy's entry (e.g. censored counts). duration: the trials' length, which
    a count per trial names in its unit.
    """
    entries = []
    for name in tree.names():
        if name not in metric_values:
            continue
        values = [float(v) for v in metric_values[name]]
        pred = tree.predecessor(name)
        paper = tree.paper.get(name)
        entry = {
            "name": name,
            "predecessor": pred,
            "n": len(values),
            "mean": float(np.mean(values)) if values else math.nan,
            # Sample standard deviation, as a paper reporting n = 20 trials would.
            "std": float(np.std(values, ddof=1)) if len(values) > 1 else 0.0,
            "values": values,
            "vs_predecessor": (welch_one_sided(values, metric_values[pred])
                               if pred in metric_values else None),
            "paper": {"mean": paper[0], "std": paper[1]} if paper else None,
        }
        entry.update((extra or {}).get(name, {}))
        entries.append(entry)
    return {"tree": tree.name, "metric": tree.metric, "unit": tree.unit_for(duration), "strategies": entries}


def table_markdown(summary: dict) -> str:
    """table.md: measured figures beside the paper's, with the test against the predecessor."""
    unit = summary["unit"]
    lines = [
        f"# {summary['tree']}: {summary['metric']} ({unit})",
        "",
        "| strategy | n | measured mean +/- std | paper mean +/- std | vs predecessor: t | p (one-sided) | confidence |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in summary["strategies"]:
        paper = e["paper"]
        vs = e["vs_predecessor"]
        t = "" if not vs or vs["t"] is None else f"{vs['t']:.2f}"
        p = "" if not vs or vs["p_one_sided"] is None else f"{vs['p_one_sided']:.4f}"
        c = "" if not vs else percent_down(vs["confidence"])
        extra = f" ({e['censored']} censored)" if e.get("censored") else ""
        reported = f"{paper['mean']} +/- {paper['std']}" if paper else ""  # a tree of one's own: none
        lines.append(
            f"| {e['name']} | {e['n']} | {e['mean']:.2f} +/- {e['std']:.2f}{extra} | "
            f"{reported} | {t} | {p} | {c} |"
        )
    return "\n".join(lines) + "\n"


def counts_within(event_times, horizon: float) -> list[int]:
    """Per trial, how many of its events (e.g. feeding times [s]) came within `horizon` s."""
    return [sum(1 for t in times if t <= horizon + 1e-9) for times in event_times]


def horizons(tree, event_times: dict, durations) -> list[dict]:
    """The count metric as if the trials had ended after each of `durations` seconds.

    event_times: strategy -> per-trial lists of event times. The same trials, cut short:
    a count per trial is a step function of the trial length, and this shows how the
    comparison with each predecessor depends on where the trial ends.
    """
    out = []
    for duration in durations:
        values = {s: counts_within(times, duration) for s, times in event_times.items()}
        doc = summarize(tree, values, duration=duration)
        out.append({"duration": duration, "unit": doc["unit"],
                    "strategies": [{k: e[k] for k in ("name", "mean", "std", "vs_predecessor")}
                                   for e in doc["strategies"]]})
    return out


def horizons_markdown(tree_name: str, metric: str, rows: list[dict]) -> str:
    """horizons.md: one line per trial length, mean +/- std (confidence vs predecessor)."""
    names = [e["name"] for e in rows[0]["strategies"]] if rows else []
    lines = [f"# {tree_name}: {metric} of the same trials cut short at each length", "",
             "| trial length [s] | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for row in rows:
        cells = []
        for e in row["strategies"]:
            vs = e["vs_predecessor"]
            conf = "" if not vs else f" ({percent_down(vs['confidence'])})"
            cells.append(f"{e['mean']:.2f} +/- {e['std']:.2f}{conf}")
        lines.append(f"| {row['duration']:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
