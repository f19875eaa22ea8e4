"""The compiled physics tick (``_plant_kernel.c``) flies the Python physics' numbers.

Whole ROS-free closed loops (:func:`quadrnn_ros.tools.flight.fly`: the controller's logic on
the emulated M100) with either implementation of :meth:`Autopilot._physics_step`, on the
plants the SIL and the matrix fly and on the paths the realistic plant does not take (first
order, no rotor limits, a sinusoidal disturbance, a gust, a failed motor, a payload step,
the backstepping attitude law): the same numbers within 1e-9 (measured: at most 4e-15 m).
The only arithmetic that may differ is the mixer's 4 x 4 products, which numpy leaves to
OpenBLAS (its summation order depends on the CPU).
"""


import numpy as np
import pytest
from quadrnn_ros.plant import autopilot, presets
from quadrnn_ros.plant.autopilot_config import config_from_params
from quadrnn_ros.plant.autopilot_params import default_params
from quadrnn_ros.tools.flight import fly

pytestmark = pytest.mark.skipif('c' not in autopilot.PHYSICS_BACKENDS,
                                reason='the compiled physics is not built here')


def _realistic():
    return dict(presets.REALISTIC_M100)


CASES = {
    'realistic': _realistic,
    'ideal (backstepping attitude law)': dict,
    'first order, faults, no rotor limits': lambda: {
        'attitude_emulation': 'first_order', 'sinusoid.enabled': True,
        'faults.motor.index': 2, 'faults.motor.start': 2.0, 'faults.motor.fraction': 0.2,
        'faults.gust.start': 1.0, 'faults.gust.velocity': [1.0, 0.5, 0.0],
        'faults.payload.start': 2.5, 'faults.payload.mass': 0.3, 'rotor_limits': False},
    'realistic, failed motor': lambda: {
        **_realistic(), 'faults.motor.index': 4, 'faults.motor.start': 1.0,
        'faults.motor.fraction': 0.3},
}


@pytest.mark.parametrize('case', sorted(CASES))
def test_the_compiled_tick_flies_the_python_tick(monkeypatch, case):
    flights = {}
    for backend in ('python', 'c'):
        monkeypatch.setattr(autopilot, 'DEFAULT_PHYSICS', backend)
        flights[backend] = fly(sim=CASES[case](), duration=4.0)
    python, compiled = flights['python'], flights['c']
    assert len(python.time) == len(compiled.time) == 200
    assert np.all(np.isfinite(compiled.position))
    for name in ('position', 'thrust_percent', 'tilt_command'):
        # NaN where no setpoint was sent yet (the first tick's telemetry is still on its way)
        np.testing.assert_allclose(getattr(compiled, name), getattr(python, name), rtol=0.0,
                                   atol=1e-9, equal_nan=True, err_msg=name)
    assert compiled.failsafe_activations == python.failsafe_activations


def test_the_backend_is_chosen_when_the_vehicle_is_built(monkeypatch):
    assert autopilot.DEFAULT_PHYSICS == 'c'
    assert autopilot.Autopilot().physics == 'c'
    assert autopilot.Autopilot(physics='python').physics == 'python'
    monkeypatch.setattr(autopilot, 'DEFAULT_PHYSICS', 'python')
    assert autopilot.Autopilot().physics == 'python'
    with pytest.raises(ValueError, match='physics must be one of'):
        autopilot.Autopilot(physics='fortran')


def test_one_tick_matches_and_a_reconfigured_drag_is_seen():
    config = config_from_params(default_params() | _realistic())
    vehicles = [autopilot.Autopilot(config, physics=backend) for backend in ('python', 'c')]
    for vehicle in vehicles:
        vehicle.command([0.1, -0.05, 45.0, 0.2, 0x22])
        vehicle.step_ticks(300)
    states = [vehicle.state.to_vector() for vehicle in vehicles]
    assert np.max(np.abs(states[0] - states[1])) <= 1e-12
    assert np.max(np.abs(states[0] - states[1])) < np.max(np.abs(states[0])) * 1e-12 + 1e-12
    # Quadratic drag raised while flying: both implementations feel it.
    params = default_params() | _realistic() | {'drag.quadratic': [0.5, 0.5, 0.5]}
    for vehicle in vehicles:
        vehicle.reconfigure(config_from_params(params))
        vehicle.step_ticks(300)
    after = [vehicle.state.to_vector() for vehicle in vehicles]
    assert np.max(np.abs(after[0] - after[1])) <= 1e-9
    assert np.max(np.abs(after[1] - states[1])) > 0.0


def _one_tick_at_a_time(monkeypatch):
    monkeypatch.setattr(autopilot.Autopilot, '_chunk_ticks', lambda self, n: 0)


@pytest.mark.parametrize('extra', [{}, {'attitude_emulation': 'first_order'},
                                   {'attitude.delay': 0.0, 'motor.time_constant': 0.0},
                                   {'wind.turbulence': 0.0}])
def test_a_chunk_of_ticks_flies_the_bits_of_one_tick_after_another(monkeypatch, extra):
    config = config_from_params(default_params() | _realistic() | extra)
    chunked = autopilot.Autopilot(config)
    with monkeypatch.context() as patch:
        _one_tick_at_a_time(patch)
        single = autopilot.Autopilot(config)
        single.command([0.1, -0.05, 45.0, 0.2, 0x22])
        single.step_ticks(450)
        single.command([-0.2, 0.1, 47.0, -0.1, 0x22])
        for _ in range(30):
            single.step_ticks(17)
        expected = (single.state.to_vector(), single.applied_inputs, single.wind_velocity,
                    single.pop_telemetry())
    chunked.command([0.1, -0.05, 45.0, 0.2, 0x22])
    chunked.step_ticks(450)
    chunked.command([-0.2, 0.1, 47.0, -0.1, 0x22])  # 510 ticks: the setpoint times out
    runs = []
    original = autopilot.Autopilot._physics_chunk
    monkeypatch.setattr(autopilot.Autopilot, '_physics_chunk',
                        lambda self, n: runs.append(original(self, n)) or runs[-1])
    for _ in range(30):
        chunked.step_ticks(17)
    assert sum(runs) > 300  # most ticks ran in chunks
    got = (chunked.state.to_vector(), chunked.applied_inputs, chunked.wind_velocity,
           chunked.pop_telemetry())
    assert chunked.tick == single.tick
    for ours, theirs in zip(got[:3], expected[:3]):
        assert np.array_equal(ours, theirs)
    assert repr(got[3]) == repr(expected[3])


@pytest.mark.parametrize('extra', [
    {}, {'drag.rotor_coefficient': 0.0, 'drag.quadratic': [0.0, 0.0, 0.0]},
    {'drag.rotor_coefficient': 1e-4, 'drag.quadratic': [0.1, 0.2, 0.3]}])
def test_the_compiled_derivative_is_the_python_one_to_the_bit(extra):
    vehicle = autopilot.Autopilot(config_from_params(default_params() | _realistic() | extra))
    model = vehicle.model
    rng = np.random.default_rng(3)
    for _ in range(200):
        x = rng.normal(size=12)
        u = np.array([20.0, 0.1, -0.1, 0.01]) + rng.normal(size=4)
        wind, d_p, d_a = rng.normal(size=(3, 3))
        w_bar, speed_sum = rng.normal(), 1000.0 + rng.normal()
        ours = autopilot._KERNEL.derivative(vehicle._kernel_params, model.mass, x, u, w_bar,
                                            wind, tuple(d_p), tuple(d_a), speed_sum)
        theirs = model.derivative(x, u, w_bar, wind, d_p, d_a, speed_sum)
        assert np.array_equal(np.array(ours), theirs)
