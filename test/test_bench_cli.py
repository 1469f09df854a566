"""scripts/bench.py as a user runs it: options checked before anything starts, and the
multi-process stack benchmark (issue 15, item 5) reporting its hosting beside single hosting.
Short trials: what is checked is what the benchmark reports, not how fast this machine is."""
import json
import os
import subprocess
import sys

import pytest
import yaml

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCH = os.path.join(REPO, "scripts", "bench.py")
TICK_PERIOD = yaml.safe_load(open(os.path.join(REPO, "src", "khepera_sim", "defaults", "khepera.yaml")))["tick_period"]


def bench(*args, timeout=900):
    return subprocess.run([sys.executable, BENCH, *args], capture_output=True, text=True, timeout=timeout,
                          cwd=REPO)


@pytest.mark.parametrize("args, message", [
    (["sim", "--hosting", "per-node"], "--hosting applies to the stack benchmark only"),
    (["stack", "--hosting", "per-robot"], "invalid choice: 'per-robot'"),
    (["stack", "--duration", "nan"], "must be a finite number > 0"),
    (["stack", "--repeats", "0"], "must be >= 1"),
])
def test_bad_options_are_refused_with_one_line(args, message):
    out = bench(*args, timeout=60)
    assert out.returncode == 2 and message in out.stderr and "Traceback" not in out.stderr, out.stderr


@pytest.mark.timeout(900)   # a hang guard: two short trials and the children's start-up
def test_stack_per_layer_reports_it_beside_single_hosting(tmp_path):
    out = bench("stack", "--hosting", "per-layer", "--duration", "3", "--repeats", "1",
                "--json", str(tmp_path / "b.json"))
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads((tmp_path / "b.json").read_text())["stack"]
    assert result["hosting"] == "per-layer" and result["repeats"] == 1 and result["duration"] == 3.0
    assert result["rtf_per_layer"] > 0 and result["rtf_single"] > 0
    assert result["rtf_per_layer_rounds"] == [result["rtf_per_layer"]]
    assert result["single_over"] == pytest.approx(result["rtf_single"] / result["rtf_per_layer"], rel=0.02)
    # Both hostings drive the robot along the same path, and no last-resort timeout fired.
    assert result["same_trajectory"] is True and result["degraded"] is False
    assert result["target_rtf"] == 15.0 and result["target_met"] == (result["rtf_per_layer"] >= 15.0)
    # CPU over every process of the trial: seven processes trading DDS messages cost more per
    # tick than one, and the bound is what that CPU allows on the machine's cores.
    assert result["cpu_ms_per_tick_per_layer"] > result["cpu_ms_per_tick_single"] > 0
    assert result["rtf_cpu_bound_per_layer"] == pytest.approx(
        1e3 * TICK_PERIOD / (result["cpu_ms_per_tick_per_layer"] / result["cores"]), rel=0.01)
    # One process per layer and the run's own; each schema process takes at least its /clock
    # per tick from DDS, and the layers' reports to one another besides.
    from experiment_harness import runconfig
    from schema_nodes.hosting import groups
    graphs = runconfig.build_graphs("foraging", "approach_general_feeder_position", runconfig.load("foraging"))
    layers = len(groups(graphs, "per-layer"))
    assert result["dds_processes_per_layer"] == 1 + layers
    assert result["dds_deliveries_per_tick_per_layer"] > 2 * layers
    assert result["ring_cpu_us_per_delivery"] > 0
    assert result["ring_cpu_ms_per_tick_per_layer"] == pytest.approx(
        result["dds_deliveries_per_tick_per_layer"] * result["ring_cpu_us_per_delivery"] / 1e3, rel=0.01)
    assert out.stdout.startswith("stack: {")
