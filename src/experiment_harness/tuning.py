"""Automated development of a layer: search a strategy's parameters for viability.

A candidate is a copy of the tree's parameter file (the tree's parameter file) with the searched
values set. Its score is the mean difference, over the search seeds of every world,
between the strategy's metric with the candidate and its predecessor's with the
parameter file as it is (the predecessor is evaluated once and kept in the study). The
search is an Optuna study in `<out>/study.db` (sqlite): rerunning the same command
resumes it up to the budget. The report evaluates the best candidate, the strategy as
configured and the predecessor on held-back seeds the search never used. Nothing is
written into the tree's parameter file: the tuned values go to `<out>/best.yaml`.
"""
from __future__ import annotations

import json
import math
import os

import yaml

from . import runconfig
from .evaluation import Evaluation, metric_of
from strategy_trees import viability
from strategy_trees.composition import effective_params
from strategy_trees.registry import load_tree


class TuneError(ValueError):
    """A search that cannot run as asked (a parameter, range, budget or study mismatch)."""


# --------------------------------------------------------------------------- inputs


def parse_params(text: str, tree_params: dict) -> dict[str, tuple[float, float]]:
    """'move.speed=0.08:0.16,low_energy.threshold=1.5:1.9' -> {name: (low, high)}.

    Names are section.key of the tree's parameter file; only numeric values can be searched.
    """
    numeric = sorted(f"{section}.{key}" for section, values in tree_params.items() for key, value in values.items()
                     if isinstance(value, (int, float)) and not isinstance(value, bool))
    ranges: dict[str, tuple[float, float]] = {}
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        name, sep, span = part.partition("=")
        low_text, colon, high_text = span.partition(":")
        if not sep or not colon:
            raise TuneError(f"--params {part!r}: expected section.key=low:high, e.g. move.speed=0.08:0.16")
        name = name.strip()
        if name not in numeric:
            raise TuneError(f"--params {name}: unknown parameter; numeric parameters of the tree: {', '.join(numeric)}")
        try:
            low, high = float(low_text), float(high_text)
        except ValueError:
            raise TuneError(f"--params {part!r}: low and high must be numbers") from None
        if not (math.isfinite(low) and math.isfinite(high)) or not low < high:
            raise TuneError(f"--params {name}: the range {low_text}:{high_text} must have finite low < high")
        if name in ranges:
            raise TuneError(f"--params {name}: given twice")
        ranges[name] = (low, high)
    if not ranges:
        raise TuneError("--params: name at least one parameter, e.g. move.speed=0.08:0.16")
    return ranges


def world_files(directory: str | None) -> list[str | None]:
    """The worlds of the search: every *.yaml of `directory`, sorted; None: the default world."""
    if directory is None:
        return [None]
    if not os.path.isdir(directory):
        raise TuneError(f"--worlds {directory}: not a directory")
    files = sorted(os.path.join(os.path.abspath(directory), f) for f in os.listdir(directory)
                   if f.endswith((".yaml", ".yml")))
    if not files:
        raise TuneError(f"--worlds {directory}: no .yaml world files")
    return files


def candidate_params(base: dict, values: dict[str, float]) -> dict:
    """The tree's parameters with `values` (section.key -> value) set; `base` is left as it is."""
    params = json.loads(json.dumps(base))
    for name, value in values.items():
        section, key = name.split(".", 1)
        params.setdefault(section, {})[key] = float(value)  # a derived parameter: set in the file
    return params


# --------------------------------------------------------------------------- search


class Search:
    """One tuning run: the settings, the Optuna study on disk and the evaluations it needs."""

    def __init__(self, tree: str, strategy: str, ranges: dict, budget: int, worlds: list, trials: int,
                 holdout: int, duration: float, seed: int, jobs: int, out: str, backend=None, log=print,
                 hosting: str = "single"):
        if budget < 1:
            raise TuneError(f"--budget must be at least 1, got {budget}")
        self.tree, self.strategy, self.ranges, self.budget = tree, strategy, ranges, budget
        self.worlds, self.trials, self.holdout, self.duration = worlds, trials, holdout, duration
        self.seed, self.jobs, self.out, self.backend, self.log = seed, jobs, out, backend, log
        # Not in settings(): every hosting gives the same trials (test/test_evaluation.py), so a
        # study searched in the plain loop may be resumed in single hosting and the other way.
        self.hosting = hosting
        module_tree = load_tree(tree)
        self.predecessor = module_tree.predecessor(strategy)
        if self.predecessor is None:
            raise TuneError(f"{strategy} is the tree's first strategy: it has no predecessor to be viable against")
        cfg = runconfig.load(tree)
        self.base = cfg["params"]  # the parameter files' values; candidates add the searched ones
        self.configured = effective_params(load_tree(tree), cfg)  # what the schemas get (derived too)
        os.makedirs(out, exist_ok=True)
        self.study = self._open_study()

    def settings(self) -> dict:
        """What the study's scores depend on: a rerun must ask for the same to resume it."""
        return {"tree": self.tree, "strategy": self.strategy, "predecessor": self.predecessor,
                "ranges": {k: list(v) for k, v in sorted(self.ranges.items())},
                "worlds": [w or "default" for w in self.worlds], "trials": self.trials,
                "duration": self.duration, "seed": self.seed}

    def _open_study(self):
        import optuna
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        storage = f"sqlite:///{os.path.abspath(os.path.join(self.out, 'study.db'))}"
        study = optuna.create_study(study_name=f"{self.tree}-{self.strategy}", storage=storage,
                                    direction="maximize", load_if_exists=True,
                                    sampler=optuna.samplers.TPESampler(seed=self.seed))
        stored = study.user_attrs.get("settings")
        if stored is None:
            study.set_user_attr("settings", self.settings())
        elif stored != self.settings():
            changed = sorted(k for k in self.settings() if stored.get(k) != self.settings()[k])
            raise TuneError(f"{self.out}: holds a study with other settings ({', '.join(changed)}); "
                            "rerun with the same options to resume it, or choose another --out")
        return study

    def completed(self) -> list:
        import optuna
        return [t for t in self.study.trials if t.state == optuna.trial.TrialState.COMPLETE]

    # ------------------------------------------------------------------ evaluations

    def _values(self, strategies, seed: int, trials: int, params: dict | None, label: str) -> dict:
        """{strategy: {world: [metric per seed]}} of `trials` seeded trials in every world."""
        params_file = None
        if params is not None:
            params_file = os.path.join(self.out, "candidates", f"{label}.yaml")
            os.makedirs(os.path.dirname(params_file), exist_ok=True)
            with open(params_file, "w") as handle:
                yaml.safe_dump(params, handle, sort_keys=False)
        values: dict = {s: {} for s in strategies}
        for i, world in enumerate(self.worlds):
            ev = Evaluation(self.tree, strategies, trials, self.duration, seed, min(self.jobs, trials), world,
                            os.path.join(self.out, "runs", label, f"world{i}"), hosting=self.hosting,
                            backend=self.backend, params_file=params_file)
            try:
                ev.start()
                failed = ev.collect()
            finally:
                ev.stop()
            if failed or len(ev.lines) != trials * len(strategies):
                tail = "".join(line for lines in getattr(ev, "stderr", {}).values() for line in lines[-5:])
                raise RuntimeError(f"{label}: {failed} worker(s) failed in world {world or 'default'}\n{tail}")
            for s in strategies:
                rows = sorted((r["seed"], metric_of(self.tree, r["summary"])) for r in ev.lines if r["strategy"] == s)
                values[s][world or "default"] = [v for _, v in rows]
        return values

    def predecessor_values(self) -> dict:
        """The predecessor's search-seed values per world, evaluated once per study."""
        stored = self.study.user_attrs.get("predecessor")
        if stored is None:
            self.log(f"tune: {self.predecessor} (the predecessor) on the search seeds")
            stored = self._values([self.predecessor], self.seed, self.trials, None, "predecessor")[self.predecessor]
            self.study.set_user_attr("predecessor", stored)
        return stored

    def score(self, candidate: dict, predecessor: dict) -> tuple[float, dict]:
        """Mean difference of the metric over all worlds and seeds, and the Welch test beside it."""
        new = [v for w in self.settings()["worlds"] for v in candidate[w]]
        old = [v for w in self.settings()["worlds"] for v in predecessor[w]]
        test = viability.welch_one_sided(new, old)
        return sum(new) / len(new) - sum(old) / len(old), test

    def run(self, progress=None) -> int:
        """Evaluate candidates until the study holds `budget` complete ones; returns how many ran now."""
        import optuna
        predecessor = self.predecessor_values()
        distributions = {name: optuna.distributions.FloatDistribution(low, high)
                         for name, (low, high) in sorted(self.ranges.items())}
        ran = 0
        while len(self.completed()) < self.budget:
            trial = self.study.ask(distributions)
            try:
                values = self._values([self.strategy], self.seed, self.trials,
                                      candidate_params(self.base, trial.params), f"trial{trial.number:04d}")
            except BaseException:
                self.study.tell(trial, state=optuna.trial.TrialState.FAIL)
                raise
            difference, test = self.score(values[self.strategy], predecessor)
            trial.set_user_attr("values", values[self.strategy])
            trial.set_user_attr("t", test["t"])
            trial.set_user_attr("confidence", test["confidence"])
            self.study.tell(trial, difference)
            ran += 1
            if progress:
                progress(trial.number, trial.params, difference)
        return ran

    # ------------------------------------------------------------------ report

    def report(self) -> dict:
        """best.yaml, report.md, report.json and search.png in `out` (held-back seeds evaluated now)."""
        best = self.study.best_trial
        held_seed = self.seed + self.trials
        self.log(f"tune: held-back seeds {held_seed}..{held_seed + self.holdout - 1}: "
                 f"{self.predecessor} and {self.strategy} as configured, then tuned")
        configured = self._values([self.predecessor, self.strategy], held_seed, self.holdout, None, "heldback")
        tuned = self._values([self.strategy], held_seed, self.holdout, candidate_params(self.base, best.params),
                             "heldback-tuned")[self.strategy]
        rows = [(f"{self.predecessor} (predecessor)", configured[self.predecessor]),
                (f"{self.strategy} ({self.params_name()})", configured[self.strategy]),
                (f"{self.strategy} (tuned)", tuned)]
        doc = {"settings": self.settings(), "budget": self.budget, "completed": len(self.completed()),
               "best": {"trial": best.number, "params": best.params, "score": best.value,
                        "confidence": best.user_attrs.get("confidence")},
               "held_back_seeds": list(range(held_seed, held_seed + self.holdout)),
               "held_back": {label: values for label, values in rows}}
        with open(os.path.join(self.out, "best.yaml"), "w") as handle:
            handle.write(f"# tune.py: best of {len(self.completed())} candidates (trial {best.number}); "
                         f"not applied to {self.params_name()}\n")
            yaml.safe_dump(best_sections(best.params), handle, sort_keys=False)
        with open(os.path.join(self.out, "report.json"), "w") as handle:
            json.dump(doc, handle, indent=2)
        with open(os.path.join(self.out, "report.md"), "w") as handle:
            handle.write(self.markdown(doc, rows))
        search_figure(self.study, os.path.join(self.out, "search.png"), self.tree, self.strategy)
        return doc

    def params_name(self) -> str:
        """The file name of the tree's parameter file (never written by tuning)."""
        path = load_tree(self.tree).params_file
        return os.path.basename(path) if path else "the tree's parameters"

    def markdown(self, doc: dict, rows) -> str:
        best = doc["best"]
        unit = load_tree(self.tree).unit_for(self.duration)
        lines = [f"# Tuning {self.strategy} against {self.predecessor}", "",
                 f"{doc['completed']} candidate(s), each {self.trials} trials x {self.duration:g} s in "
                 f"{len(self.worlds)} world(s), seeds {self.seed}..{self.seed + self.trials - 1}; "
                 f"score: mean difference to the predecessor ({unit}).", "",
                 f"Best (trial {best['trial']}, score {best['score']:+.3f}):", ""]
        lines += [f"- `{name}`: {value:.6g} (configured: {self.configured[name.split('.')[0]][name.split('.')[1]]:.6g})"
                  for name, value in sorted(best["params"].items())]
        lines += ["", f"Held-back seeds {doc['held_back_seeds'][0]}..{doc['held_back_seeds'][-1]} "
                  "(not used by the search):", "",
                  "| | " + " | ".join(w for w in self.settings()["worlds"]) + " | all | vs predecessor |",
                  "|---|" + "---|" * (len(self.worlds) + 2)]
        old = [v for w in self.settings()["worlds"] for v in rows[0][1][w]]
        for label, values in rows:
            pooled = [v for w in self.settings()["worlds"] for v in values[w]]
            cells = [_mean_std(values[w]) for w in self.settings()["worlds"]] + [_mean_std(pooled)]
            vs = "" if values is rows[0][1] else _welch(pooled, old)
            lines.append(f"| {label} | " + " | ".join(cells) + f" | {vs} |")
        lines += ["", f"The tuned values are in best.yaml; {self.params_name()} is unchanged.", ""]
        return "\n".join(lines)


def best_sections(params: dict) -> dict:
    """{'move.speed': 0.1} -> {'move': {'speed': 0.1}} (the parameter file's layout)."""
    sections: dict = {}
    for name, value in sorted(params.items()):
        section, key = name.split(".", 1)
        sections.setdefault(section, {})[key] = float(value)
    return sections


def _mean_std(values) -> str:
    n = len(values)
    mean = sum(values) / n
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else 0.0
    return f"{mean:.2f} +/- {std:.2f}"


def _welch(new, old) -> str:
    test = viability.welch_one_sided(new, old)
    if test["t"] is None or test.get("confidence") is None:  # e.g. two constant samples
        return "n/a" + (f": {test['reason']}" if test.get("reason") else "")
    return f"t = {test['t']:.2f}, {viability.percent_down(test['confidence'])}"


def search_figure(study, path: str, tree: str, strategy: str) -> None:
    """Score per candidate with the best so far, and each parameter's value against the score."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    names = sorted({n for t in done for n in t.params})
    fig, axes = plt.subplots(1, 1 + len(names), figsize=(4.5 * (1 + len(names)), 3.6), squeeze=False)
    ax = axes[0][0]
    numbers, scores = [t.number for t in done], [t.value for t in done]
    best = [max(scores[:i + 1]) for i in range(len(scores))]
    ax.plot(numbers, scores, "o", label="candidate")
    ax.step(numbers, best, where="post", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel("score (mean difference to the predecessor)")
    ax.legend(fontsize=8)
    for ax, name in zip(axes[0][1:], names):
        ax.scatter([t.params[name] for t in done], scores)
        span = done[-1].distributions[name]
        ax.set_xlim(span.low, span.high)  # the searched range
        ax.set_xlabel(name)
        ax.set_ylabel("score")
    fig.suptitle(f"{tree}: tuning {strategy}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
