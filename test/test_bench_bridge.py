"""The bridge latency benchmark (test/bench_bridge.py) runs and gives sane numbers.

A short run (2 s after the warm-up): every row is measured from enough messages, its figures
are ordered (median <= p99 <= max) and plausible for loopback, and the section lands in the
results JSON and the report. No timing bar beyond sanity: the figures depend on the machine.
"""

import json

import bench_bridge
import pytest
from quadrnn_ros.tools import report

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DURATION = 2.0


@pytest.fixture(scope='module')
def section():
    """One short benchmark run."""
    return bench_bridge.measure(DURATION)


def test_every_path_is_measured_with_sane_numbers(section):
    rows = section['rows']
    assert len(rows) == 4
    for row in rows:
        assert report.measured(row), row
        assert 0.0 < row['median_ms'] <= row['p99_ms'] <= row['max_ms'], row
        # Loopback with no injected latency: the median well below the 1234.5 s of a clock
        # offset left in (the figures themselves are the benchmark's: a loaded machine was seen
        # at a 33 ms median, a starved one holds messages for a second).
        assert row['median_ms'] < 10000.0, row
    counts = {row['label'].split(':')[0]: row['messages'] for row in rows}
    # Every path flows: attitude and imu at 100 Hz, velocity and local_position at 50 Hz,
    # setpoints at 50 Hz, so even a tenth of each rate is a flow, not a trickle left over from
    # the warm-up. (The three processes share two cores with whatever else runs: a busy moment
    # was seen to deliver 29 % of the setpoints in this short run. The rates themselves are the
    # benchmark's figures, not this test's.)
    assert rows[0]['messages'] >= 0.1 * 300 * DURATION, counts
    assert rows[1]['messages'] >= 0.1 * 50 * DURATION, counts
    assert rows[2]['messages'] >= 0.1 * bench_bridge.SETPOINT_RATE * DURATION, counts
    assert rows[3]['messages'] >= 0.1 * 50 * DURATION, counts
    # The offset estimate is within a round trip's asymmetry: milliseconds (under 1 ms idle).
    assert abs(section['clock_offset_error_ms']) < 25.0


def test_the_section_goes_into_the_results_and_the_report(section, tmp_path):
    results, out = tmp_path / 'results.json', tmp_path / 'results.md'
    skipped = {'status': report.NOT_MEASURED, 'reason': 'not part of this test'}
    results.write_text(json.dumps(dict({'machine': {'cpu_model': 'test'}}, **{
        name: skipped for name in ('compute', 'quality', 'robustness', 'figures')})),
        encoding='utf-8')
    bench_bridge.merge(section, str(results), str(out))
    data = json.loads(results.read_text(encoding='utf-8'))
    assert data['bridge']['rows'][0]['messages'] == section['rows'][0]['messages']
    markdown = out.read_text(encoding='utf-8')
    assert '## Bridge latency (rosbridge)' in markdown
    for row in section['rows']:
        assert f"| {row['label']} | {report.fmt(row['median_ms'])} | " \
            f"{report.fmt(row['p99_ms'])} |" in markdown
    # Without the section (bench alone), the report says it was not measured.
    del data['bridge']
    assert 'not measured: no data' in report.render(data)
