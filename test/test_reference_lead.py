"""Tests of the adaptive lead on the reference jerk (quadrnn_ros.control.reference_lead)."""

import math

import numpy as np
import pytest
from quadrnn_ros.control import reference_lead
from quadrnn_ros.control.reference_lead import ReferenceLead
from quadrnn_ros.control.supervisor import OffboardSupervisor
from quadrnn_ros.control.supervisor_config import SupervisorConfig

K1 = (1.0, 1.0, 2.0)
K2 = (2.0, 2.0, 3.0)
RATE_HZ = 50.0
OMEGA = 2.0 * math.pi / 10.0   # rad/s: the y axis of the 20 s lemniscate


def test_the_jerk_is_the_rate_of_the_reference_acceleration():
    lead = ReferenceLead(0.1, K1, K2)
    dt, amplitude = 1.0 / RATE_HZ, 0.4
    worst = 0.0
    for k in range(int(20 * RATE_HZ)):
        t = k * dt
        lead.feed_forward(dt if k else 0.0, [amplitude * math.sin(OMEGA * t)] * 3)
        if t > 1.0:
            exact = amplitude * OMEGA * math.cos(OMEGA * t)
            worst = max(worst, abs(lead.jerk[0] - exact), abs(lead.jerk[1] - exact))
            assert lead.jerk[2] == 0.0  # the lead is horizontal
    # The 0.1 s washout lags the jerk by about atan(0.1 OMEGA) = 3.6 deg: within 7 % of it.
    assert 0.0 < worst < 0.07 * amplitude * OMEGA
    # A tick with dt <= 0 (an engagement) restarts the washout: no jerk, no lead.
    assert np.all(lead.feed_forward(0.0, [5.0, 5.0, 5.0]) == 0.0)


def test_a_step_of_the_reference_acceleration_gives_a_bounded_lead():
    # A held reference drops its acceleration to zero at once: the jerk spikes for a washout,
    # the feed-forward stays within MAX_FEED_FORWARD.
    lead = ReferenceLead(0.1, K1, K2)
    lead.theta = np.array([1.0, -0.5, 0.0])
    dt = 1.0 / RATE_HZ
    lead.feed_forward(0.0, [3.0, 3.0, 3.0])
    extra = lead.feed_forward(dt, [0.0, 0.0, 0.0])
    assert lead.jerk[0] < -20.0  # the spike: -3 m/s^2 in one tick reads about -27 m/s^3
    assert extra.tolist() == [-reference_lead.MAX_FEED_FORWARD, reference_lead.MAX_FEED_FORWARD,
                              0.0]


def _track(rate, lag, drag=0.0, duration=120.0):
    """Fly the y reference ``sin(OMEGA t)`` [m] through a first-order acceleration lag.

    The plant: acceleration ``a_dot = (a_cmd - a) / lag`` minus an unmodelled drag
    ``drag * v`` [1/s], physics at 500 Hz; the law: the backstepping position law's error
    dynamics (K1, K2) at 50 Hz with the lead's feed-forward; x and z held at rest. Returns the
    lead and the RMS y error [m] over the last 20 s.
    """
    lead = ReferenceLead(rate, K1, K2)
    sub, dt = 10, 1.0 / RATE_HZ
    p, v, a = np.zeros(3), np.zeros(3), np.zeros(3)
    errors = []
    for k in range(int(duration * RATE_HZ)):
        t = k * dt
        ref_p = np.array([0.0, math.sin(OMEGA * t), 0.0])
        ref_v = np.array([0.0, OMEGA * math.cos(OMEGA * t), 0.0])
        ref_a = np.array([0.0, -OMEGA ** 2 * math.sin(OMEGA * t), 0.0])
        e1, e1_dot = p - ref_p, v - ref_v
        e2 = e1_dot + np.array(K1) * e1
        command = (ref_a + lead.feed_forward(dt if k else 0.0, ref_a) - np.array(K2) * e2 - e1
                   - np.array(K1) * e1_dot)
        lead.adapt(dt if k else 0.0, e2, lag)
        for _ in range(sub):
            h = dt / sub
            a = a + h * (command - a) / lag
            v = v + h * (a - drag * v)
            p = p + h * v
        if t >= duration - 20.0:
            errors.append(e1[1])
    return lead, float(np.sqrt(np.mean(np.square(errors))))


def test_the_lead_learns_a_first_order_lag():
    # Behind a first-order lag T the exact feed-forward is T times the jerk: theta -> T.
    lead, rms = _track(0.3, lag=0.3)
    assert lead.theta[1] == pytest.approx(0.3, abs=0.03)
    assert lead.theta[0] == 0.0 and lead.theta[2] == 0.0  # no jerk, no learning
    _, rms_without = _track(0.0, lag=0.3)
    assert rms < 0.2 * rms_without


def test_drag_makes_the_lead_negative():
    # Unmodelled drag d v needs a_ref + d v_ref = a_ref - (d / OMEGA^2) j_ref on a sinusoid.
    drag = 0.1
    lead, rms = _track(0.3, lag=0.01, drag=drag)
    assert lead.theta[1] == pytest.approx(0.01 - drag / OMEGA ** 2, abs=0.03)
    _, rms_without = _track(0.0, lag=0.01, drag=drag)
    assert rms < 0.2 * rms_without


def test_the_lead_stays_within_its_bounds_and_does_not_learn_when_frozen():
    lead = ReferenceLead(1.0, K1, K2)
    dt = 1.0 / RATE_HZ
    for k in range(2000):
        # A ramp of the acceleration: a constant jerk of 1 m/s^3, so e2 of one sign pushes.
        lead.feed_forward(dt if k else 0.0, [k * dt] * 3)
        lead.adapt(dt, [-10.0, 10.0, 10.0], 0.3)
    assert lead.jerk.tolist() == pytest.approx([1.0, 1.0, 0.0])
    assert lead.theta[0] == reference_lead.BOUNDS[1] and lead.theta[1] == reference_lead.BOUNDS[0]
    assert lead.theta[2] == 0.0
    held = lead.theta.copy()
    for k in range(100):
        lead.feed_forward(dt, [math.cos(k * dt)] * 3)
        lead.adapt(dt, [10.0, -10.0, 1.0], 0.3, frozen=True)
        lead.adapt(dt, [math.nan, 1.0, 1.0], 0.3)  # a non-finite e2 is not learnt from
    assert np.array_equal(lead.theta, held)
    # reset() forgets the filters, not what was learnt.
    lead.reset()
    assert np.array_equal(lead.theta, held) and np.all(lead.jerk == 0.0)


@pytest.mark.parametrize('rate', [-0.1, 1.5, math.nan, math.inf])
def test_an_invalid_rate_is_refused(rate):
    with pytest.raises(ValueError, match='rate'):
        ReferenceLead(rate, K1, K2)
    with pytest.raises(ValueError, match='reference_lead_rate'):
        SupervisorConfig(reference_lead_rate=rate)


def test_the_supervisor_runs_the_lead_in_the_backstepping_laws_unless_switched_off():
    from quadrnn_ros.common.params import load_vehicle
    from quadrnn_ros.control.supervisor_config import REFERENCE_LEAD_RATE
    nominal = load_vehicle('m100')
    # The default design has it, set from the measured attitude lag (not learnt: rate 0).
    default = OffboardSupervisor(nominal).reference_lead
    assert default is not None and default.rate == 0.0 and REFERENCE_LEAD_RATE > 0.0
    assert OffboardSupervisor(nominal, SupervisorConfig(reference_lead_rate=0.0)).reference_lead \
        is None
    # With the paper's error-trained observer it is learnt at the rate given.
    paper = SupervisorConfig(reference_lead_rate=0.2, observer_training='error')
    assert OffboardSupervisor(nominal, paper).reference_lead.rate == 0.2
    # The laws without the observer ignore the rate (so one file serves every law): the pid has
    # no e2, and on the classical law e2 carries the wind and drag the lead would learn.
    for law in ('classical', 'pid'):
        config = SupervisorConfig(controller=law, reference_lead_rate=0.1)
        assert OffboardSupervisor(nominal, config).reference_lead is None, law
