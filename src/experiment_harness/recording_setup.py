"""What a recorded run contains: the topics, and the run information that reproduces it."""
from __future__ import annotations

from recording.recorder import ANALYSIS_TOPICS, Recorder, run_info

from .runconfig import abs_path

# Everything the issue asks a recording to hold: simulator topics, /clock, every schema's
# activation and percept topic, suppression and drive in control (fnmatch patterns).
RUN_TOPICS = ANALYSIS_TOPICS + (
    "/*/ir_*", "/*/camera/image_raw", "/*/activation", "/*/percept", "/*/suppression",
    "/sim/markers",
)


def describe_run(cfg: dict, tree: str, strategy: str, seed: int, hosting: str, duration: float,
                 rate, faults=()) -> dict:
    """The fields scripts/replay.py needs, next to the configuration files' contents."""
    return {
        "tree": tree,
        "strategy": strategy,
        "seed": seed,
        "hosting": hosting,
        "duration": duration,
        "rate": rate,
        "faults": [f.spec for f in faults],
        "config_roles": {role: entry["path"] for role, entry in cfg["files"].items()},
        "robot_overrides": cfg.get("robot_overrides") or {},
    }


def recorder(out_dir: str, cfg: dict, args, strategy: str, duration: float, faults=(), storage="mcap",
             context=None, local_taps=True) -> Recorder:
    """A Recorder for a bringup run (args: the parsed bringup options). ``local_taps``: record
    the schema topics of this process from the in-process bus (see recording.recorder)."""
    fields = describe_run(cfg, args.tree, strategy, args.seed, args.hosting, duration, args.rate, faults)
    info = run_info(config_files=[abs_path(e["path"]) for e in cfg["files"].values()], **fields)
    # Keys by role as well as by path: replay rebuilds the files under the same roles.
    info["config_by_role"] = {role: entry["text"] for role, entry in cfg["files"].items()}
    return Recorder(out_dir, topics=list(RUN_TOPICS), storage=storage, run_info=info, context=context,
                    local_taps=local_taps)


def close(rec: Recorder) -> OSError | None:
    """Close the run's bag; a write that fails (a full disk) is returned, not raised: the
    run's summary must still be printed and written."""
    try:
        rec.close()
    except OSError as err:
        return err
    return None


def describe_failure(err: OSError, out_dir: str) -> str:
    """One line for a recording that failed to write: what, and what is left of the bag."""
    what = err.strerror or str(err)
    return (f"{what}; recording stopped, the run with it. The bag holds what was flushed before: "
            f"`python scripts/record.py --reindex {out_dir}` makes it a complete bag once there is room")
