"""bringup.py's outputs: checked before the run, a seed argparse refuses, and a recording
onto a full disk that keeps the run's summary (exit 1, one line, no traceback)."""
import json
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BRINGUP = os.path.join(REPO, "scripts", "bringup.py")
RECORD = os.path.join(REPO, "scripts", "record.py")


def bringup(*args, preexec_fn=None, timeout=300):
    return subprocess.run([sys.executable, BRINGUP, *args], capture_output=True, text=True, timeout=timeout,
                          cwd=REPO, preexec_fn=preexec_fn)


@pytest.mark.parametrize("args, message", [
    (["--summary", "/no/such/dir/s.json"], "--summary /no/such/dir/s.json: no such directory /no/such/dir"),
    (["--summary", "/proc/s.json"], "--summary /proc/s.json: cannot write in /proc"),
    (["--summary", "docs"], "--summary docs: is a directory"),
    (["--record", "/no/such/dir/bag"], "--record /no/such/dir/bag: no such directory"),
    (["--record", "docs"], "--record docs: already exists"),
    (["--seed", "-1"], "expected a seed from 0 to 2^63 - 1, got -1"),
    (["--seed", str(2 ** 63)], "expected a seed from 0 to 2^63 - 1"),
    (["--seed", "x"], "expected a whole number"),
])
def test_bad_outputs_and_seeds_are_refused_before_the_run(args, message):
    proc = bringup("foraging", "--rate", "max", "--duration", "1", "--quiet", *args, timeout=120)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert message in proc.stderr and "Traceback" not in proc.stderr
    assert "ROS_DOMAIN_ID=" not in proc.stdout                  # the run never started
    assert not Path("/no/such/dir").exists()


def test_the_largest_seed_runs(tmp_path):
    summary = tmp_path / "s.json"
    proc = bringup("foraging", "--rate", "max", "--duration", "1", "--quiet", "--seed", str(2 ** 63 - 1),
                   "--summary", str(summary))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(summary.read_text())["seed"] == 2 ** 63 - 1


def _file_size_limit(nbytes):
    """In the child: files may not grow past nbytes (EFBIG, as a full disk gives ENOSPC)."""
    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # the write fails instead of killing
        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))
    return apply


@pytest.mark.timeout(400)
def test_a_recording_that_runs_out_of_room_keeps_the_summary_and_a_repairable_bag(tmp_path):
    from rosbags.highlevel import AnyReader

    from recording.bagreader import load_run

    bag, summary = tmp_path / "bag", tmp_path / "s.json"
    proc = bringup("foraging", "--rate", "max", "--duration", "120", "--quiet", "--seed", "4",
                   "--record", str(bag), "--summary", str(summary), preexec_fn=_file_size_limit(3_000_000))
    assert proc.returncode == 1, proc.stderr[-3000:]
    # one line, and no executor's "Exception in ... callback" report before it
    [line] = [x for x in proc.stderr.splitlines() if x.strip()]
    assert line.startswith(f"bringup: --record {bag}: File too large; recording stopped") and "--reindex" in line
    assert "(recording failed)" in proc.stdout and "trajectory sha256" in proc.stdout
    result = json.loads(summary.read_text())
    assert result["end"] == "recording failed" and 0 < result["sim_time"] < 120
    # what was flushed before the failure: the streaming reader reads it as it is ...
    run = load_run(bag)
    assert run.run_config["seed"] == 4 and len(run.pose["khepera1"]["ticks"]) > 50
    # --reindex writes a complete copy: without room for it, one line and the bag unchanged
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    rep = subprocess.run([sys.executable, RECORD, "--reindex", str(bag)], capture_output=True, text=True,
                         timeout=120, cwd=REPO, preexec_fn=_file_size_limit(1_000_000))
    assert rep.returncode == 1 and "needs that much free space" in rep.stderr and "Traceback" not in rep.stderr
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before
    # ... and once there is room, --reindex makes it a bag the standard readers open
    rep = subprocess.run([sys.executable, RECORD, "--reindex", str(bag)], capture_output=True, text=True,
                         timeout=120, cwd=REPO)
    assert rep.returncode == 0, rep.stderr[-2000:]
    with AnyReader([bag]) as reader:
        poses = [c for c in reader.connections if c.topic == "/khepera1/pose"]
        assert sum(c.msgcount for c in poses) == len(run.pose["khepera1"]["ticks"])



@pytest.mark.timeout(400)
def test_the_bag_of_a_killed_bringup_opens_with_the_standard_readers_after_reindex(tmp_path):
    import time

    from rosbags.highlevel import AnyReader

    from recording.bagreader import load_run

    bag = tmp_path / "bag"
    proc = subprocess.Popen([sys.executable, BRINGUP, "foraging", "--rate", "1.0", "--duration", "120", "--quiet",
                             "--seed", "2", "--record", str(bag)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True, cwd=REPO, start_new_session=True)
    try:
        assert "ROS_DOMAIN_ID=" in proc.stdout.readline()   # the run has started
        mcap = bag / "bag.mcap"
        deadline = time.monotonic() + 300                     # a bound for a hung run only
        while not (mcap.exists() and mcap.stat().st_size > 200_000):  # chunks flushed (every 0.5 s)
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    with pytest.raises(Exception):                            # no footer: rosbags refuses it as it is
        with AnyReader([bag]):
            pass
    streamed = len(load_run(bag).pose["khepera1"]["ticks"])
    rep = subprocess.run([sys.executable, RECORD, "--reindex", str(bag)], capture_output=True, text=True,
                         timeout=120, cwd=REPO)
    assert rep.returncode == 0, rep.stderr[-2000:]
    with AnyReader([bag]) as reader:
        assert reader.message_count > 0
        poses = [c for c in reader.connections if c.topic == "/khepera1/pose"]
        assert sum(c.msgcount for c in poses) == streamed > 0
