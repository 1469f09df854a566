"""The DDS delivery benchmark (schema_nodes.dds_bench): a message goes round a ring of
processes as often as asked, and the CPU per delivery is what the ring used."""
import pytest

from schema_nodes import dds_bench


@pytest.mark.timeout(300)   # a hang guard: three processes' start-up on a loaded machine
def test_a_ring_of_three_passes_every_message_and_reports_its_cost():
    result = dds_bench.measure(processes=3, laps=40, burst=2)
    assert result["processes"] == 3 and result["laps"] == 40 and result["burst"] == 2
    assert result["deliveries"] == 3 * 40 * 2          # every message round every member
    assert result["cpu_us_per_delivery"] > 0 and result["wall_us_per_delivery"] > 0


@pytest.mark.parametrize("processes, laps, burst", [(1, 10, 1), (2, 0, 1), (2, 10, 0)])
def test_an_impossible_ring_is_refused(processes, laps, burst):
    with pytest.raises(ValueError, match="a ring needs"):
        dds_bench.measure(processes, laps, burst)
