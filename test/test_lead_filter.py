"""Tests of the phase lead on the position law's feedback (plain pytest, ROS-free)."""

import math

import numpy as np
import pytest

from quadrnn_ros.common.params import load_vehicle
from quadrnn_ros.control.backstepping import PositionBackstepping, PositionGains
from quadrnn_ros.control.lead_filter import LeadFilter, ROLLOFF_FACTOR
from quadrnn_ros.control.margins import loop_margins

DT = 0.02


def _continuous(s, lead_time, ratio):
    """C(s) of the lead with its roll-off, for a complex frequency s."""
    pole = ratio * lead_time
    return (1.0 + lead_time * s) / ((1.0 + pole * s) * (1.0 + pole / ROLLOFF_FACTOR * s))


def test_step_response_follows_the_continuous_lead_and_settles_at_unit_gain():
    """On a unit step: the first tick's kick exactly, then the continuous response, then 1."""
    lead_time, ratio, dt = 0.4, 0.4, 0.001
    lead = LeadFilter([lead_time, lead_time, 0.0], ratio)
    assert np.array_equal(lead.update(np.zeros(3), 0.0), np.zeros(3))
    a, b = ratio * lead_time, ratio * lead_time / ROLLOFF_FACTOR
    first = lead.update(np.ones(3), dt)
    assert first[0] == pytest.approx((1.0 - math.exp(-dt / b)) / ratio, rel=1e-12)
    assert first[2] == 1.0                      # T = 0: that axis passes through
    peak = first[0]
    for k in range(2, 3000):
        y = lead.update(np.ones(3), dt)
        peak = max(peak, y[0])
        t = k * dt
        # step response of (1 + T s) / ((1 + a s) (1 + b s))
        expected = (1.0 - (a - lead_time) / (a - b) * math.exp(-t / a)
                    - (lead_time - b) / (a - b) * math.exp(-t / b))
        assert y[0] == pytest.approx(expected, abs=0.02 / ratio), t
        assert y[1] == y[0] and y[2] == 1.0
    assert y[0] == pytest.approx(1.0, abs=1e-6)  # unit gain at DC
    assert 0.7 / ratio < peak < 1.0 / ratio      # the kick, blunted by the roll-off


def test_a_sinusoid_gets_the_gain_and_phase_of_the_continuous_lead():
    lead_time, ratio, dt = 0.4, 0.4, 0.001
    omega = 1.0 / (lead_time * math.sqrt(ratio))     # the lead's largest advance
    lead = LeadFilter([lead_time, 0.0, 0.0], ratio)
    t = np.arange(0.0, 20.0, dt)
    out = np.array([lead.update(np.array([math.sin(omega * ti), 0.0, 0.0]), dt if i else 0.0)[0]
                    for i, ti in enumerate(t)])
    tail = t > 10.0
    # Fit a sin + b cos over the steady tail.
    basis = np.column_stack([np.sin(omega * t[tail]), np.cos(omega * t[tail])])
    a, b = np.linalg.lstsq(basis, out[tail], rcond=None)[0]
    expected = _continuous(1j * omega, lead_time, ratio)
    assert math.hypot(a, b) == pytest.approx(abs(expected), rel=5e-3)
    advance = math.degrees(math.atan2(b, a))
    assert advance == pytest.approx(math.degrees(np.angle(expected)), abs=0.2)
    # 25.4 deg of the lead alone, less the roll-off's 4.5 deg
    assert 20.5 < advance < 21.5


def test_reset_and_a_zero_interval_start_in_steady_state_without_a_kick():
    lead = LeadFilter([0.4, 0.4, 0.0], 0.4)
    lead.update(np.zeros(3), 0.0)
    kick = lead.update(np.full(3, 2.0), DT)[0]     # the kick of a step, less the roll-off's
    assert kick == pytest.approx(5.0 * (1.0 - math.exp(-DT * ROLLOFF_FACTOR / 0.16)))
    lead.reset()
    assert np.array_equal(lead.update(np.full(3, 3.0), DT), np.full(3, 3.0))
    assert np.array_equal(lead.update(np.full(3, 1.0), 0.0), np.full(3, 1.0))
    assert not LeadFilter([0.0, 0.0, 0.0], 0.4).active
    assert not LeadFilter([0.4, 0.4, 0.4], 1.0).active


@pytest.mark.parametrize('times, ratio', [([0.4, -0.1, 0.0], 0.4), ([0.4, math.nan, 0.0], 0.4),
                                          ([0.4, 0.4, 0.0], 0.0), ([0.4, 0.4, 0.0], 1.5),
                                          ([0.4, 0.4, 0.0], math.nan)])
def test_invalid_leads_are_refused_with_the_name(times, ratio):
    with pytest.raises(ValueError, match='lead_'):
        LeadFilter(times, ratio)
    with pytest.raises(ValueError, match='lead_'):
        PositionGains(lead_time=times, lead_ratio=ratio)


def _law(lead_time):
    nominal = load_vehicle('m100')
    return PositionBackstepping(nominal, PositionGains(lead_time=lead_time))


def _step(law, position, dt):
    zero = np.zeros(3)
    return law.update(dt, np.asarray(position, dtype=float), zero, np.array([0.0, 0.0, 2.0]),
                      zero, zero, 0.0)


def test_the_law_leads_its_feedback_only_and_keeps_its_steady_state():
    """A position error step: the led law reacts harder at first, then the same."""
    plain, led = _law(0.0), _law((0.4, 0.4, 0.0))
    start = [0.0, 0.0, 2.0]
    for law in (plain, led):
        _step(law, start, 0.0)
    error = [0.05, -0.03, 2.02]
    first_plain, first_led = _step(plain, error, DT), _step(led, error, DT)
    ratio = led.gains.lead_ratio
    # The hover thrust (feed-forward, gravity) is not led; the horizontal feedback is.
    accel_plain, accel_led = first_plain.u_p / plain.nominal.mass, first_led.u_p / led.nominal.mass
    rolloff = ratio * 0.4 / ROLLOFF_FACTOR
    kick = (1.0 - math.exp(-DT / rolloff)) / ratio      # 1.58: 1 / ratio through the roll-off
    assert accel_led[:2] == pytest.approx(accel_plain[:2] * kick, rel=1e-9)
    assert accel_led[2] == pytest.approx(accel_plain[2], rel=1e-12)
    for _ in range(200):
        last_plain, last_led = _step(plain, error, DT), _step(led, error, DT)
    assert last_led.u_p == pytest.approx(last_plain.u_p, rel=1e-6)
    led.reset()
    assert led.lead._x is None


def test_the_lead_gives_the_slowest_attitude_loop_its_phase_margin_back():
    """Linear margins of one axis of the default (K1 1, K2 2, eta 1.2, attitude gain 1.1)."""
    for wn, delay in ((5.0, 0.07), (7.07, 0.05), (10.0, 0.07), (20.0, 0.01)):
        plain = loop_margins(1.0, 2.0, eta=1.2, wn=wn, gain=1.1, delay=delay)
        led = loop_margins(1.0, 2.0, eta=1.2, wn=wn, gain=1.1, delay=delay, lead_time=0.4,
                           lead_ratio=0.4)
        assert led.phase_margin > plain.phase_margin + 8.0, (wn, delay)
        assert led.phase_margin > 5.0 and led.gain_margin > 1.5, (wn, delay)
    assert loop_margins(1.0, 2.0, eta=1.2, wn=5.0, gain=1.1, delay=0.07).phase_margin < 0.0
