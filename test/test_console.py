"""The live status line of bringup.py is never broken by a log line (issue 15, item 2).

Log lines come from C (rcutils, on fd 2), from Python and from child processes; each must
start on a cleared line and the status line must be drawn again after it
(src/experiment_harness/console.py).
"""
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT / "src"))


def segments(out: str):
    """The output cut where the terminal would start a new line or go back to column 0."""
    return [s for s in re.split(r"\r\x1b\[K|\r|\n", out) if s.strip()]


def test_log_lines_from_fd2_and_children_go_above_the_status_line():
    script = textwrap.dedent("""
        import os, subprocess, sys
        from experiment_harness.console import StatusLine
        with StatusLine() as line:
            line.show("STATUS one")
            os.write(2, b"LOG from C-level fd 2\\n")
            print("LOG from python stderr", file=sys.stderr)
            subprocess.run([sys.executable, "-c", "import sys; sys.stderr.write('LOG from a child\\\\n')"])
            line.show("STATUS two")
            os.write(2, b"LOG last")                      # no newline: still a line of its own
        print("SUMMARY")
    """)
    out = subprocess.run([sys.executable, "-c", script], env=ENV, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, timeout=60).stdout.decode()   # bytes: keep every \r
    parts = segments(out)
    assert not [p for p in parts if "STATUS" in p and "LOG" in p], out
    logs = [p.strip() for p in parts if "LOG" in p]
    assert logs == ["LOG from C-level fd 2", "LOG from python stderr", "LOG from a child", "LOG last"], out
    assert out.count("\r\x1b[K") == 4                      # the status line was cleared before each
    assert parts[-1] == "SUMMARY" and parts[-2].startswith("STATUS two")   # and drawn again after


def test_bringup_warnings_do_not_land_in_the_status_line():
    # A killed schema makes its receivers warn (silent source) while the status line runs.
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "bringup.py"), "foraging", "--rate", "2.0",
                           "--duration", "6", "--fault", "kill:obstacle_sense@1"], env=ENV,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=300)
    out = proc.stdout.decode()
    assert proc.returncode == 0, out
    parts = segments(out)
    warnings = [p for p in parts if "WARN" in p]
    assert warnings, out                                    # the run did log
    assert not [p for p in parts if "t=" in p and "WARN" in p], out
    assert all(p.lstrip().startswith("[WARN]") for p in warnings), warnings
