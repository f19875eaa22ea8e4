"""The paper's claims on the full-length offline studies.

Each scenario is flown once per module by every controller (rnn, classical, pid) with the
default seed; the tests then only read the metrics. The pid figures are reported (printed,
``pytest -s``) but only its stability is asserted: the baseline is tuned as a flight stack
would tune it (docs/baselines.md), not to win or lose.
"""

import math

import numpy as np
import pytest

from quadrnn_ros.tools.scenarios import CONTROLLERS, run, SCENARIOS


def _fly(name):
    return {kind: run(SCENARIOS[name], kind)[0] for kind in CONTROLLERS}


@pytest.fixture(scope='module')
def regulation():
    return _fly('regulation')


@pytest.fixture(scope='module')
def lemniscate():
    return _fly('lemniscate')


def _norm(values):
    return float(np.linalg.norm(values))


def _report(label, metrics, key):
    rnn = _norm(metrics['rnn'][key])
    lines = [f'{label} {key} norm [cm]: ' + ', '.join(
        f'{kind} {100.0 * _norm(m[key]):.2f}' for kind, m in metrics.items())]
    for other in ('classical', 'pid'):
        lines.append(f'{label} rnn/{other} {key} norm ratio: '
                     f'{rnn / _norm(metrics[other][key]):.3f}')
    print('\n' + '\n'.join(lines))


@pytest.mark.slow
class TestRegulation:
    """Section V: set-point regulation with -20 % model error and 0.2 sin(0.6 t)."""

    def test_full_length_and_nobody_diverges(self, regulation):
        for kind, metrics in regulation.items():
            assert metrics['duration_s'] == pytest.approx(20.0), kind
            assert not metrics['diverged'], kind

    def test_rnn_steady_state_error_at_most_2_cm_every_axis(self, regulation):
        steady = regulation['rnn']['steady_rms_error_m']
        assert max(steady) <= 0.02, steady

    def test_rnn_steady_state_norm_at_most_a_tenth_of_classical(self, regulation):
        _report('regulation', regulation, 'steady_rms_error_m')
        rnn = _norm(regulation['rnn']['steady_rms_error_m'])
        classical = _norm(regulation['classical']['steady_rms_error_m'])
        assert rnn <= 0.1 * classical, (rnn, classical)

    def test_rnn_thrust_effort_at_most_2_percent_above_classical(self, regulation):
        rnn, classical = regulation['rnn']['u_rms'][0], regulation['classical']['u_rms'][0]
        assert rnn <= 1.02 * classical, (rnn, classical)

    def test_largest_weight_finite_and_below_1e3(self, regulation):
        weight = regulation['rnn']['weights_max_abs']
        assert math.isfinite(weight) and 0.0 < weight < 1e3, weight


@pytest.mark.slow
class TestLemniscate:
    """Section VI in simulation: M100, -20 % model error, 2.85 m/s wind to the south-west."""

    def test_full_length_and_nobody_diverges(self, lemniscate):
        for kind, metrics in lemniscate.items():
            assert metrics['duration_s'] == pytest.approx(40.0), kind
            assert not metrics['diverged'], kind

    def test_rnn_max_error_at_most_10_cm_every_axis(self, lemniscate):
        worst = lemniscate['rnn']['max_error_m']
        assert max(worst) <= 0.10, worst

    def test_rnn_rms_norm_at_most_half_of_classical(self, lemniscate):
        rnn = _norm(lemniscate['rnn']['rms_error_m'])
        classical = _norm(lemniscate['classical']['rms_error_m'])
        assert rnn <= 0.5 * classical, (rnn, classical)

    def test_pid_is_stable_and_its_ratio_is_reported(self, lemniscate):
        _report('lemniscate', lemniscate, 'rms_error_m')
        _report('lemniscate', lemniscate, 'max_error_m')
        pid = lemniscate['pid']
        assert not pid['diverged']
        assert all(math.isfinite(v) for v in pid['rms_error_m'] + pid['max_error_m'])
