"""The viability test (paper section 3.2): each strategy against its predecessor.

Mean, standard deviation, a one-sided Welch t-test ("is the new strategy better?") and
the confidence level reached, next to the paper's own figures. Two constant samples leave
the t-test undefined (reported as such, with the reason, never as 100%). Survival times
with censored trials (alive at the trial's end) are also compared with a one-sided
log-rank test and summarised by their Kaplan-Meier curves.
"""
from __future__ import annotations

import math

import numpy as np


def _stats():
    """scipy.stats, imported at first use: every trial worker imports this module (through
    experiment_harness.evaluation) but only the parent tests, and importing scipy.stats
    costs about a second of CPU."""
    from scipy import stats
    return stats


def undefined(test: str, reason: str) -> dict:
    """A comparison the data cannot decide: no statistic, no confidence, and why."""
    return {"test": test, "t": None, "p_one_sided": None, "confidence": None, "reason": reason}


def _constant(sample) -> bool:
    return len(sample) > 0 and float(np.ptp(sample)) == 0.0


def welch_one_sided(new, old) -> dict:
    """One-sided test of mean(new) > mean(old): Welch's t-test (the paper's).

    Returns {"test", "t", "p_one_sided", "confidence", "reason"}. Two constant samples give
    no variance to test against: undefined (confidence None, with the reason), never 100%.
    A constant sample against a varying one is a one-sample t-test of the varying one
    against the constant's value (what Welch's test becomes when one variance is zero).
    """
    new, old = np.asarray(new, float), np.asarray(old, float)
    if len(new) < 2 or len(old) < 2:
        return undefined("welch", f"fewer than 2 trials (n = {len(new)} vs {len(old)})")
    if _constant(new) and _constant(old):
        if new[0] == old[0]:
            return undefined("welch", f"identical constant samples ({new[0]:.2f} in every trial of both)")
        return undefined("welch", f"both samples constant ({new[0]:.2f} vs {old[0]:.2f}): no variance to test")
    sign = 1.0
    if _constant(old):
        result = _stats().ttest_1samp(new, old[0], alternative="greater")
        test = f"one-sample t vs constant {old[0]:g}"
    elif _constant(new):
        result = _stats().ttest_1samp(old, new[0], alternative="less")
        test, sign = f"one-sample t vs constant {new[0]:g}", -1.0  # t's sign: mean(new) - mean(old)
    else:
        result = _stats().ttest_ind(new, old, equal_var=False, alternative="greater")
        test = "welch"
    t, p = sign * float(result.statistic), float(result.pvalue)
    return {"test": test, "t": t, "p_one_sided": p, "confidence": 1.0 - p, "reason": None}


def censored_data(times, censored):
    """scipy.stats.CensoredData of survival times with a flag per trial: True = alive at the
    trial's end (right-censored)."""
    times = np.asarray(times, float)
    flags = np.asarray(censored, bool)
    return _stats().CensoredData(uncensored=times[~flags], right=times[flags])


def logrank_one_sided(new, new_censored, old, old_censored) -> dict:
    """One-sided log-rank test: does `new` survive longer than `old`?

    Censored trials (alive at the end) count as at risk until their end, which a t-test
    on the times cannot express. Returns {"test", "z", "p_one_sided", "confidence",
    "reason"}; z < 0: fewer deaths in `new` than expected under equal survival.
    """
    if len(new) < 1 or len(old) < 1:
        return {**undefined("logrank", "an empty sample"), "z": None}
    if all(new_censored) and all(old_censored):
        return {**undefined("logrank", "no deaths in either sample"), "z": None}
    with np.errstate(invalid="ignore", divide="ignore"):
        result = _stats().logrank(censored_data(new, new_censored), censored_data(old, old_censored),
                               alternative="less")  # 'less': new's failure rate is lower
    z, p = float(result.statistic), float(result.pvalue)
    if not (math.isfinite(z) and math.isfinite(p)):
        return {**undefined("logrank", "identical survival times: no variance to test"), "z": None}
    return {"test": "logrank", "z": z, "t": None, "p_one_sided": p, "confidence": 1.0 - p, "reason": None}


def kaplan_meier(times, censored) -> dict:
    """The Kaplan-Meier estimate of the survival function: steps at each death time.

    Returns {"times": [0, t1, ...], "survival": [1.0, S(t1), ...], "median": the first
    time S drops to 0.5 or below (None if it never does: more than half censored)}.
    """
    if not len(times):
        return {"times": [], "survival": [], "median": None}
    if all(censored):
        return {"times": [0.0], "survival": [1.0], "median": None}
    sf = _stats().ecdf(censored_data(times, censored)).sf
    xs = [0.0] + [float(x) for x in sf.quantiles]
    ys = [1.0] + [float(y) for y in sf.probabilities]
    median = next((x for x, y in zip(xs, ys) if y <= 0.5 + 1e-12), None)
    return {"times": xs, "survival": ys, "median": median}


def holds(vs: dict | None, level: float) -> bool | None:
    """Whether a comparison reaches `level` (one-sided); None when the test is undefined."""
    if not vs or vs.get("confidence") is None:
        return None
    return vs["confidence"] >= level


def confidence_text(vs: dict | None) -> str:
    """The confidence for a table: rounded down, or 'n/a' when the test is undefined."""
    if not vs:
        return ""
    return "n/a" if vs.get("confidence") is None else percent_down(vs["confidence"])


def percent_down(confidence: float) -> str:
    """A confidence level as a percentage rounded down to 0.1: read against a threshold
    (the paper's 99%), 0.98950 must not show as 99.0%."""
    return f"{math.floor(1000 * confidence + 1e-9) / 10:.1f}%"


def summarize(tree, metric_values: dict, extra: dict | None = None, duration: float = 120.0,
              censored: dict | None = None) -> dict:
    """The summary.json document for a tree: one entry per strategy, bottom-up.

    metric_values: strategy -> list of per-trial values. extra: strategy -> dict merged
    into that strategy's entry (e.g. censored counts). duration: the trials' length, which
    a count per trial names in its unit. censored: strategy -> per-trial flags (True =
    alive at the end) for survival times; adds the log-rank test against the predecessor
    ("logrank_vs_predecessor") and the Kaplan-Meier curve ("kaplan_meier").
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
        if censored is not None:
            entry.update(survival_entry(name, pred, metric_values, censored))
        entry.update((extra or {}).get(name, {}))
        entries.append(entry)
    return {"tree": tree.name, "metric": tree.metric, "unit": tree.unit_for(duration), "strategies": entries}


def survival_entry(name: str, pred: str | None, times: dict, censored: dict) -> dict:
    """The survival fields of a strategy's entry: flags, Kaplan-Meier, log-rank vs predecessor."""
    flags = [bool(c) for c in censored[name]]
    out = {"censored_trials": flags, "kaplan_meier": kaplan_meier(times[name], flags),
           "logrank_vs_predecessor": None}
    if pred in times:
        out["logrank_vs_predecessor"] = logrank_one_sided(times[name], flags, times[pred], censored[pred])
    return out


def _stat_cells(vs: dict | None, key: str) -> tuple[str, str, str]:
    """(statistic, p, confidence) cells of a comparison; 'n/a: reason' when undefined."""
    if not vs:
        return "", "", ""
    if vs.get("confidence") is None:
        return "", "", f"n/a: {vs['reason']}"
    return f"{vs[key]:.2f}", f"{vs['p_one_sided']:.4f}", percent_down(vs["confidence"])


def table_markdown(summary: dict) -> str:
    """table.md: measured figures beside the paper's, with the test against the predecessor
    (survival times: the log-rank test beside the paper's t-test, and the median survival)."""
    unit = summary["unit"]
    survival = any("logrank_vs_predecessor" in e for e in summary["strategies"])
    head = "| strategy | n | measured mean +/- std | paper mean +/- std | vs predecessor: t | p (one-sided) | confidence |"
    rule = "|---|---|---|---|---|---|---|"
    if survival:
        head += " median survival (Kaplan-Meier) | log-rank z | p (one-sided) | confidence |"
        rule += "---|---|---|---|"
    lines = [f"# {summary['tree']}: {summary['metric']} ({unit})", "", head, rule]
    for e in summary["strategies"]:
        paper = e["paper"]
        t, p, c = _stat_cells(e["vs_predecessor"], "t")
        extra = f" ({e['censored']} censored)" if e.get("censored") else ""
        paper_text = f"{paper['mean']} +/- {paper['std']}" if paper else ""
        line = (f"| {e['name']} | {e['n']} | {e['mean']:.2f} +/- {e['std']:.2f}{extra} | "
                f"{paper_text} | {t} | {p} | {c} |")
        if survival:
            median = e["kaplan_meier"]["median"]
            median_text = "not reached" if median is None else f"{median:.1f}"
            z, lp, lc = _stat_cells(e["logrank_vs_predecessor"], "z")
            line += f" {median_text} | {z} | {lp} | {lc} |"
        lines.append(line)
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
            conf = "" if not vs else f" ({confidence_text(vs)})"
            cells.append(f"{e['mean']:.2f} +/- {e['std']:.2f}{conf}")
        lines.append(f"| {row['duration']:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
