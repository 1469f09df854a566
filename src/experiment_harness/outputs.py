"""Output paths checked before the work: a run that cannot write its results refuses to
start, with one line, instead of failing after its trials."""
from __future__ import annotations

import os
import tempfile


class OutputError(ValueError):
    """An output path that cannot be written; the message names the option and the path."""


def _probe(directory: str, what: str, path: str) -> None:
    """Create and remove a file in `directory`: the only check that holds for root too."""
    try:
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".write-probe-"):
            pass
    except OSError as err:
        raise OutputError(f"{what} {path}: cannot write in {directory}: {err.strerror}") from None


def check_file(path: str, what: str) -> str:
    """A file the run will write at its end: its folder exists and takes a file; an
    existing file is a regular file that can be opened for writing (not truncated here)."""
    directory = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise OutputError(f"{what} {path}: is a directory")
    if not os.path.isdir(directory):
        raise OutputError(f"{what} {path}: no such directory {directory}")
    if os.path.exists(path):
        try:
            with open(path, "a"):
                pass
        except OSError as err:
            raise OutputError(f"{what} {path}: cannot write: {err.strerror}") from None
    else:
        _probe(directory, what, path)
    return path


def check_new_dir(path: str, what: str) -> str:
    """A directory the run will create (a bag): it does not exist, its parent takes files."""
    if os.path.exists(path):
        raise OutputError(f"{what} {path}: already exists; choose a new directory")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise OutputError(f"{what} {path}: no such directory {parent}")
    _probe(parent, what, path)
    return path


def make_dir(path: str, what: str) -> str:
    """A directory the run writes into: created if needed, and a file can be made in it."""
    if os.path.exists(path) and not os.path.isdir(path):
        raise OutputError(f"{what} {path}: exists and is not a directory")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as err:
        raise OutputError(f"{what} {path}: cannot create: {err.strerror}") from None
    _probe(path, what, path)
    return path
