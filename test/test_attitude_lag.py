"""The attitude-lag estimate and the adaptation schedule on it (control/attitude_lag.py).

The estimator is checked against loops whose lag is known: a first-order loop (the model the
estimator fits, so it must read the time constant) and DJI-like critically damped second-order
loops with a transport delay (it must read their mean lag 2 / wn + delay), driven by a tilt
command with the spectrum of a position loop's (0.3-2.5 rad/s). Then the schedule, the
supervisor's wiring and one closed loop each on a fast and a slow attitude loop.
"""

from dataclasses import replace
import math

import numpy as np
import pytest

from quadrnn_ros.common.params import load_vehicle
from quadrnn_ros.control import attitude_lag
from quadrnn_ros.control.attitude_lag import adaptation_scale, AttitudeLag, MIN_SCALE
from quadrnn_ros.control.backstepping import CommandFilter, PositionBackstepping, PositionGains
from quadrnn_ros.control.rnn import RNNConfig, RNNObserver
from quadrnn_ros.control.supervisor import OffboardSupervisor, SupervisorConfig
from quadrnn_ros.control.supervisor_config import ADAPTATION_LAG_REFERENCE

PERIOD = 0.02
FREQUENCIES = np.array([0.3, 0.6, 1.1, 1.7, 2.5])   # rad/s


def fly_loop(time_constant=None, wn=None, delay=0.0, gain=1.0, amplitude=0.05, noise=0.0,
             offset=0.0, seconds=40.0, seed=0, gap_at=None):
    """Drive a known attitude loop with a tilt command; return the estimator after it."""
    rng = np.random.default_rng(seed)
    phases = rng.uniform(0.0, 2.0 * math.pi, (2, len(FREQUENCIES)))
    estimator = AttitudeLag(ADAPTATION_LAG_REFERENCE)
    substeps = 10
    h = PERIOD / substeps
    second_order = CommandFilter(wn, 2) if wn is not None else None
    line = [np.zeros(2)] * max(1, int(round(delay / h)))
    tilt = np.zeros(2)
    for k in range(int(round(seconds / PERIOD))):
        t = k * PERIOD
        command = amplitude * np.sin(FREQUENCIES * t + phases).sum(axis=1) / 2.5
        for _ in range(substeps):
            line.append(command.copy())
            target = gain * line.pop(0)
            if second_order is not None:
                tilt = second_order.update(target, h)[0].copy()
            else:
                tilt = tilt + (target - tilt) * (1.0 - math.exp(-h / time_constant))
        measured = tilt + offset + noise * rng.standard_normal(2)
        sent = None if gap_at is not None and gap_at <= t < gap_at + 1.0 else tuple(command)
        estimator.fold(PERIOD, sent, tuple(measured))
    return estimator


@pytest.mark.parametrize('time_constant', [0.1, 0.3, 0.5])
def test_a_first_order_loop_reads_its_time_constant(time_constant):
    estimator = fly_loop(time_constant=time_constant)
    assert estimator.lag == pytest.approx(time_constant, rel=0.05)
    assert estimator.gain == pytest.approx(1.0, abs=0.03)


@pytest.mark.parametrize('wn,delay', [(5.0, 0.0), (5.0, 0.04), (10.0, 0.0), (10.0, 0.04),
                                      (20.0, 0.04)])
def test_a_second_order_loop_with_delay_reads_its_mean_lag(wn, delay):
    # DJI's loop as identified on an M100: critically damped, steady gain 1.1.
    estimator = fly_loop(wn=wn, delay=delay, gain=1.1)
    assert estimator.lag == pytest.approx(2.0 / wn + delay, abs=0.015)
    assert estimator.gain == pytest.approx(1.1, rel=0.06)


def test_the_reading_grows_with_the_lag():
    readings = [fly_loop(wn=wn, delay=delay).lag
                for wn, delay in [(20.0, 0.0), (10.0, 0.0), (10.0, 0.04), (7.07, 0.02),
                                  (5.0, 0.0), (5.0, 0.04)]]
    assert readings == sorted(readings) and len(set(readings)) == len(readings)


def test_attitude_noise_and_a_tilt_offset_do_not_move_the_reading():
    clean = fly_loop(wn=7.07, delay=0.02)
    # 0.003 rad white noise (the realistic preset's) and a 1 deg mounting offset.
    assert fly_loop(wn=7.07, delay=0.02, noise=0.003).lag == pytest.approx(clean.lag, abs=0.005)
    assert fly_loop(wn=7.07, delay=0.02, offset=math.radians(1.0)).lag == pytest.approx(
        clean.lag, abs=0.005)


def test_without_excitation_the_reading_stays_at_the_prior_and_the_rate_at_full():
    # A level hover in calm air: the command never moves.
    estimator = fly_loop(time_constant=0.6, amplitude=0.0)
    assert estimator.lag == pytest.approx(ADAPTATION_LAG_REFERENCE, abs=1e-9)
    assert estimator.scale == 1.0 and estimator.samples > 0


def test_a_gap_in_the_commands_restarts_the_filters_not_the_estimate():
    steady = fly_loop(wn=5.0, delay=0.04)
    gapped = fly_loop(wn=5.0, delay=0.04, gap_at=20.0)
    assert gapped.lag == pytest.approx(steady.lag, abs=0.01)


def test_non_finite_samples_are_skipped():
    estimator = fly_loop(wn=5.0)
    before = (estimator.lag, estimator.scale, estimator.samples)
    assert estimator.fold(PERIOD, (0.01, 0.02), (math.nan, 0.0)) == before[1]
    assert estimator.fold(PERIOD, (math.inf, 0.02), (0.0, 0.0)) == before[1]
    assert (estimator.lag, estimator.scale, estimator.samples) == before


def test_the_schedule_is_one_up_to_the_reference_then_falls_with_the_cube_to_its_floor():
    reference = 0.36
    assert adaptation_scale(0.1, reference) == 1.0
    assert adaptation_scale(reference, reference) == 1.0
    assert adaptation_scale(1.1 * reference, reference) == pytest.approx(1.1 ** -3)
    assert adaptation_scale(2.0 * reference, reference) == MIN_SCALE
    assert adaptation_scale(math.nan, reference) == 1.0
    lags = np.linspace(0.0, 1.0, 101)
    scales = [adaptation_scale(lag, reference) for lag in lags]
    assert all(a >= b for a, b in zip(scales, scales[1:]))
    assert attitude_lag.EXPONENT == 3.0


@pytest.mark.parametrize('value', [0.0, -0.1, 2.5, math.nan])
def test_an_invalid_reference_is_refused_with_its_name(value):
    with pytest.raises(ValueError, match='reference'):
        AttitudeLag(value)


@pytest.mark.parametrize('value', [-0.1, 2.5, math.nan, 1e-4])
def test_the_supervisor_setting_is_validated(value):
    with pytest.raises(ValueError, match='adaptation_lag_reference'):
        SupervisorConfig(adaptation_lag_reference=value)


def test_only_the_rnn_law_is_scheduled_and_zero_switches_it_off():
    nominal = load_vehicle('m100')
    default = OffboardSupervisor(nominal, SupervisorConfig())
    assert default.attitude_lag is not None and default.lag_schedule
    for kind in ('classical', 'pid'):
        assert OffboardSupervisor(nominal, SupervisorConfig(controller=kind)).attitude_lag is None
    # Without the schedule the lag is still measured for the reference lead's model of the
    # loop, from the same prior, but it scales nothing.
    off = OffboardSupervisor(nominal, SupervisorConfig(adaptation_lag_reference=0.0))
    assert off.attitude_lag is not None and not off.lag_schedule
    assert off.attitude_lag.reference == default.attitude_lag.reference
    # The residual-trained observer reads the velocity one measured lag ahead, so it keeps the
    # estimate too; only the paper's error-trained observer with neither lead nor schedule
    # goes without it.
    neither = SupervisorConfig(adaptation_lag_reference=0.0, reference_lead_rate=0.0)
    assert OffboardSupervisor(nominal, neither).attitude_lag is not None
    paper = replace(neither, observer_training='error')
    assert OffboardSupervisor(nominal, paper).attitude_lag is None


def test_the_scale_multiplies_gamma_in_the_update_laws():
    nominal = load_vehicle('m100')

    def law(gamma, scale):
        observer = RNNObserver(RNNConfig(seed=3, weight_bound=50.0))
        result = PositionBackstepping(nominal, PositionGains(gamma=gamma), None, observer)
        result.adaptation_scale[:] = scale
        return result

    a, b = law((0.5, 0.5, 10.0), 1.0), law((1.0, 1.0, 10.0), (0.5, 0.5, 1.0))
    for k in range(20):
        state = (np.array([0.1, -0.2, 2.0 + 0.01 * k]), np.array([0.3, 0.1, 0.0]))
        ref = (np.array([0.0, 0.0, 2.0]), np.zeros(3), np.zeros(3))
        out_a = a.update(PERIOD, *state, *ref, 0.0)
        out_b = b.update(PERIOD, *state, *ref, 0.0)
        np.testing.assert_allclose(out_a.delta, out_b.delta, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(out_a.d_hat, out_b.d_hat, rtol=1e-12, atol=1e-15)
    assert np.abs(out_a.delta).max() > 1e-3     # it adapted


def _fly(natural_frequency, delay, reference):
    from quadrnn_ros.plant import presets
    from quadrnn_ros.tools import flight
    from quadrnn_ros.tools.robustness import GRID_A_SHAPE
    damping, gain = GRID_A_SHAPE        # the matrix's loop family, whatever the preset's
    sim = presets.realistic_params({'attitude.natural_frequency': [natural_frequency] * 2 + [4.0],
                                    'attitude.damping': [damping, damping, 1.0],
                                    'attitude.gain': [gain, gain, 1.0],
                                    'attitude.delay': delay, 'physics_rate_hz': 500.0})
    record = flight.fly(sim=sim, duration=20.0, seed=2, controller_file='controller_m100.yaml',
                        controller={'model_error': -0.2,
                                    'expert.adaptation_lag_reference': reference})
    error = np.abs(record.position - record.ref_position)[record.time >= 5.0]
    return error.max(axis=0)


def test_the_law_scales_the_horizontal_adaptation_only():
    observer = RNNObserver(RNNConfig(seed=3))
    law = PositionBackstepping(load_vehicle('m100'), PositionGains(), None, observer)
    law.set_horizontal_adaptation_scale(0.25)
    np.testing.assert_array_equal(law.adaptation_scale, [0.25, 0.25, 1.0])


def test_the_supervisor_schedules_the_law_through_its_method(monkeypatch):
    supervisor = OffboardSupervisor(load_vehicle('m100'), SupervisorConfig())
    assert supervisor.lag_schedule
    scales = []
    monkeypatch.setattr(supervisor.law, 'set_horizontal_adaptation_scale', scales.append)
    supervisor._follow_attitude_lag(0.5, ADAPTATION_LAG_REFERENCE)
    assert scales == [0.5]


def test_on_a_fast_attitude_loop_the_schedule_changes_nothing_on_a_slow_one_it_acts():
    # 20 rad/s: the measured lag (~0.17 s) is below the reference: the same flight, but for a
    # few ticks at engagement where the estimate passes its prior on the way down (1e-6 m).
    np.testing.assert_allclose(_fly(20.0, 0.04, ADAPTATION_LAG_REFERENCE),
                               _fly(20.0, 0.04, 0.0), rtol=0.0, atol=1e-5)
    # 5 rad/s with 40 ms of delay (~0.46 s): the rate halves, so the flight differs. Whether
    # it is better is the robustness matrix's to say over its cells (there 10-13.5 cm became
    # 7.8-11.1 cm); on this one seed it must at least not be much worse.
    scheduled, full = _fly(5.0, 0.04, ADAPTATION_LAG_REFERENCE), _fly(5.0, 0.04, 0.0)
    assert not np.array_equal(scheduled, full)
    assert max(scheduled) < 1.15 * max(full)
