"""A short SIL flight flies the numbers recorded for it, to 1e-9.

``data/sil_reference_seed0.json`` holds a 6 s flight (in the air, realistic plant, seed 0): its
ground truth, applied inputs, setpoints and tracking metrics. It was first recorded by the code
before the lockstep executor, the compiled physics tick, the struct-coded telemetry and the
skipped unsubscribed messages, and today's SIL flew it to 1e-9 (two runs on a lightly loaded
machine); it was recorded again with the residual-trained controller, on the lockstep executor.
The physics is the same RK4 in C (``quadrnn_ros/plant/_plant_kernel.c``; only the mixer's 4 x 4
products may differ in the last bit from numpy's OpenBLAS) and the executor runs the callbacks
in rclpy's order. The Python physics is checked the same way, and both against each other on a
bring-up flight (take-off, flight, landing).

The code before the lockstep executor flew other numbers on a loaded machine (three runs with
the two cores shared by some ten busy processes: up to 2.8 mm apart in position after 0.5 s):
rclpy's executor dropped the rest of a batch of ready callbacks when the SIL's turn changed its
wait timeout after a late wake-up, which re-ordered the next batch.
:mod:`quadrnn_ros.tools.sil_lockstep` has no such path, and
:func:`test_sil.test_sil_is_deterministic` asks for the same bits.

To record the reference again (with the code to compare against on the path)::

    python test/test_sil_reference.py record test/data/sil_reference_seed0.json
"""

import json
import os
import sys

import numpy as np
import pytest

REFERENCE = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'data',
                         'sil_reference_seed0.json')
#: The reference case: simulated seconds in the air, seed.
DURATION_S = 6.0
SEED = 0
ARRAYS = ('time', 'position', 'velocity', 'euler', 'ref_position', 'ref_yaw', 'inputs',
          'setpoint_time', 'setpoints')
METRICS = ('rms_error_m', 'max_error_m', 'steady_rms_error_m', 'u_rms', 'weights_max_abs')
TOLERANCE = 1e-9


def record(flight):
    """Return the JSON-able record of a :class:`~quadrnn_ros.tools.sil_record.Flight`."""
    data = {name: np.asarray(getattr(flight, name), dtype=float).tolist() for name in ARRAYS}
    data['metrics'] = {name: flight.metrics[name] for name in METRICS}
    return data


def assert_same(flight, reference, tolerance=TOLERANCE):
    """Assert that ``flight`` flies ``reference`` (a :func:`record`) within ``tolerance``."""
    mine = record(flight)
    for name in ARRAYS:
        ours, theirs = np.asarray(mine[name]), np.asarray(reference[name])
        assert ours.shape == theirs.shape, (name, ours.shape, theirs.shape)
        assert ours.size > 0, name
        difference = float(np.max(np.abs(ours - theirs)))
        assert difference <= tolerance, (name, difference)
    for name in METRICS:
        difference = float(np.max(np.abs(np.subtract(mine['metrics'][name],
                                                     reference['metrics'][name]))))
        assert difference <= tolerance, (name, difference)


def _fly(duration=DURATION_S, **kwargs):
    from quadrnn_ros.tools import sil
    return sil.fly(None, duration, SEED, **kwargs)


def _physics(monkeypatch, backend):
    from quadrnn_ros.plant import autopilot
    if backend not in autopilot.PHYSICS_BACKENDS:
        pytest.skip(f'physics {backend!r} not built on this installation')
    monkeypatch.setattr(autopilot, 'DEFAULT_PHYSICS', backend)


@pytest.mark.ros
@pytest.mark.parametrize('backend', ['c', 'python'])
def test_a_short_sil_flight_flies_the_numbers_of_the_code_before_the_speed_up(
        monkeypatch, backend):
    with open(REFERENCE, encoding='utf-8') as stream:
        reference = json.load(stream)
    _physics(monkeypatch, backend)
    flight = _fly()
    assert len(flight.time) == len(reference['time']) == int(DURATION_S / 0.02)
    assert_same(flight, reference)


@pytest.mark.ros
@pytest.mark.slow
def test_the_compiled_physics_flies_the_python_physics_through_a_bring_up(monkeypatch):
    from quadrnn_ros.plant import autopilot
    if 'c' not in autopilot.PHYSICS_BACKENDS:
        pytest.skip('the compiled physics is not built on this installation')
    flights = {}
    for backend in ('python', 'c'):
        monkeypatch.setattr(autopilot, 'DEFAULT_PHYSICS', backend)
        flights[backend] = _fly(1.0, bring_up=True)
    python, compiled = flights['python'], flights['c']
    assert python.metrics['bring_up'] == compiled.metrics['bring_up']
    assert python.metrics['bring_up']['flight_statuses'] == [1, 2, 3, 4, 5, 1]
    assert_same(compiled, record(python))


if __name__ == '__main__':
    if len(sys.argv) != 3 or sys.argv[1] != 'record':
        sys.exit(__doc__)
    from quadrnn_ros.nodes import use_local_ros
    use_local_ros()
    with open(sys.argv[2], 'w', encoding='utf-8') as out:
        json.dump(record(_fly()), out)
        out.write('\n')
