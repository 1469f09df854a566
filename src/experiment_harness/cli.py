"""Argument types shared by the scripts: a bad value is refused by argparse with one line."""
from __future__ import annotations

import argparse
import math


def _positive_float(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not value > 0 or not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def seconds(text: str) -> float:
    """A positive, finite number of seconds."""
    return _positive_float(text, "a positive number of seconds")


def rate(text: str):
    """'max' or a positive multiple of real time."""
    return "max" if text == "max" else _positive_float(text, "'max' or a positive number for --rate")


def positive_int(text: str) -> int:
    """A whole number of at least 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1, got {value}")
    return value


def seconds_list(text: str) -> list[float]:
    """A comma-separated list of positive numbers of seconds, e.g. '90,100,110'."""
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if not parts:
        raise argparse.ArgumentTypeError(f"expected comma-separated seconds, got {text!r}")
    return [seconds(p) for p in parts]


# The seed travels as a ROS int64 parameter (the simulator's `seed`) and seeds numpy:
# a whole number from 0 to 2^63 - 1.
SEED_MAX = 2 ** 63 - 1


def seed(text: str) -> int:
    """A trial seed: a whole number from 0 to 2^63 - 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if not 0 <= value <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"expected a seed from 0 to 2^63 - 1, got {value}")
    return value
