"""A live status line that log lines never break.

ROS log lines (rcutils writes them to stderr from C, in this process and in every child
process a run starts) would land in the middle of a status line redrawn with ``\\r``.
:class:`StatusLine` therefore owns the terminal while it is active: it points file
descriptor 2 at a pipe (children started afterwards inherit it), and a thread relays each
line that comes through: clear the status line, print the log line, draw the status line
again. Both writers hold one lock, so a line is never cut by the other.
"""
from __future__ import annotations

import os
import sys
import threading


class StatusLine:
    """``with StatusLine() as status: status.show("t=1.0s ...")``; ``stream``: where the
    status line goes (default stdout); ``width``: the line is cut and padded to it."""

    CLEAR = "\r\033[K"

    def __init__(self, stream=None, width: int = 120):
        self._stream = stream if stream is not None else sys.stdout
        self._width = width
        self._lock = threading.Lock()
        self._line = ""
        self._saved_fd = None
        self._thread = None
        self._err = None

    # ------------------------------------------------------------------ status
    def show(self, line: str) -> None:
        """Draw ``line`` in place of the current status line."""
        with self._lock:
            self._line = line[:self._width * 2].ljust(self._width)
            self._stream.write("\r" + self._line)
            self._stream.flush()

    def done(self) -> None:
        """End the status line (a newline after it), e.g. before the summary."""
        with self._lock:
            if self._line:
                self._stream.write("\n")
                self._stream.flush()
            self._line = ""

    # ------------------------------------------------------------------ logs
    def __enter__(self):
        sys.stderr.flush()
        self._saved_fd = os.dup(2)
        self._err = os.fdopen(os.dup(self._saved_fd), "w", buffering=1)
        read_fd, write_fd = os.pipe()
        os.dup2(write_fd, 2)
        os.close(write_fd)
        self._thread = threading.Thread(target=self._relay, args=(read_fd,), name="status-line-logs", daemon=True)
        self._thread.start()
        return self

    def _relay(self, read_fd: int) -> None:
        with os.fdopen(read_fd, "r", errors="replace") as pipe:
            for line in pipe:                    # ends when every writer closed the pipe
                self._log_line(line)

    def _log_line(self, line: str) -> None:
        with self._lock:
            if self._line:
                self._stream.write(self.CLEAR)
                self._stream.flush()
            self._err.write(line if line.endswith("\n") else line + "\n")
            self._err.flush()
            if self._line:
                self._stream.write("\r" + self._line)
                self._stream.flush()

    def __exit__(self, *exc):
        sys.stderr.flush()
        os.dup2(self._saved_fd, 2)               # our end of the pipe closes: the relay drains and ends
        os.close(self._saved_fd)
        # Children that are still alive keep the pipe open; do not wait for them forever.
        self._thread.join(timeout=2.0)
        self.done()
        if not self._thread.is_alive():
            self._err.close()
        return False
