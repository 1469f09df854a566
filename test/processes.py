"""Helpers of the tests that start processes: whether one is still alive."""


def alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie, reaped or not, has ended)."""
    try:
        with open(f"/proc/{pid}/stat") as handle:
            return handle.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False
