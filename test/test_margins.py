"""Tests of quadrnn_ros.control.margins against closed-form loops (plain pytest)."""

import math

import numpy as np
import pytest

from quadrnn_ros.control.margins import adaptive_rate, loop_margins, loop_transfer


def _pd_crossover(kv, kp):
    # |kv j w + kp| = w^2  ->  w^4 - kv^2 w^2 - kp^2 = 0
    return math.sqrt((kv * kv + math.sqrt(kv ** 4 + 4.0 * kp * kp)) / 2.0)


def test_a_fast_inner_loop_leaves_the_pd_margin_of_a_double_integrator():
    k1, k2 = 2.0, 3.0
    kv, kp = k1 + k2, 1.0 + k1 * k2
    margins = loop_margins(k1, k2, wn=1.0e4)
    wc = _pd_crossover(kv, kp)
    assert margins.crossover == pytest.approx(wc, rel=1e-3)
    assert margins.phase_margin == pytest.approx(math.degrees(math.atan2(kv * wc, kp)), abs=0.1)
    assert margins.gain_margin == math.inf


def test_a_transport_delay_costs_crossover_times_delay_of_phase():
    fast = loop_margins(1.0, 1.5, wn=1.0e4)
    delayed = loop_margins(1.0, 1.5, wn=1.0e4, delay=0.05)
    assert delayed.crossover == pytest.approx(fast.crossover, rel=1e-3)
    lost = math.degrees(fast.crossover * 0.05)
    assert fast.phase_margin - delayed.phase_margin == pytest.approx(lost, abs=0.1)
    assert math.isfinite(delayed.gain_margin) and delayed.gain_margin > 0.0


def test_the_second_order_inner_loop_enters_as_its_own_phase():
    k1, k2, wn, zeta = 1.0, 1.5, 5.0, 1.0
    margins = loop_margins(k1, k2, wn=wn, zeta=zeta)
    wc = margins.crossover
    response = loop_transfer(np.array([wc]), k1, k2, wn=wn, zeta=zeta)[0]
    assert abs(response) == pytest.approx(1.0, abs=1e-3)
    inner = math.degrees(math.atan2(2.0 * zeta * wn * wc, wn * wn - wc * wc))
    pd = math.degrees(math.atan2((k1 + k2) * wc, 1.0 + k1 * k2))
    assert margins.phase_margin == pytest.approx(pd - inner, abs=0.2)


def test_fast_adaptation_behind_a_lagging_attitude_loop_loses_the_margin():
    """The design finding: eta ~ 25 1/s on K1 = 2, K2 = 3 is unstable behind 7 rad/s + 20 ms."""
    shipped = loop_margins(2.0, 3.0, chi=1.0, eta=25.0, wn=7.07, delay=0.02)
    slow = loop_margins(1.0, 1.5, chi=0.0, eta=0.6, wn=7.07, delay=0.02)
    assert shipped.phase_margin < 0.0
    assert slow.phase_margin > 20.0


def test_adaptive_rate_adds_the_output_layer_to_the_robust_bound():
    assert adaptive_rate(10.0) == 10.0
    assert adaptive_rate(10.0, 5.0, [1.0, 0.5]) == pytest.approx(10.0 + 5.0 * 1.25)
