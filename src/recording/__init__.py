"""Recording and offline analysis of runs (issue 6).

- :mod:`recording.recorder`: :class:`Recorder`, an rclpy node writing a rosbag2 directory
  (MCAP by default through the ``mcap`` library, sqlite3 optional through Python's
  ``sqlite3``: :mod:`recording.storage`), raw (serialized)
  subscriptions, run metadata in ``custom_data`` and on the latched ``/run/config`` topic.
- :mod:`recording.repair`: make a bag of a killed recorder (SIGKILL, power loss) readable.
- :mod:`recording.bagreader`: read a bag back (rosbags AnyReader, or the MCAP streaming
  reader for a bag whose writer never closed it).
- :mod:`recording.analysis`: plots, CSV exports and the trial metric, from the bag alone.
- :mod:`recording.bench`: ``run()``, the real-time-factor cost of recording.

Imports are lazy so that ``import recording`` costs nothing in processes that only analyse.
"""

__all__ = ["Recorder", "run_info", "reindex"]


def __getattr__(name):
    if name in ("Recorder", "run_info"):
        from . import recorder
        return getattr(recorder, name)
    if name == "reindex":
        from .repair import reindex
        return reindex
    raise AttributeError(name)
