"""Tests of quadrnn_ros.common.trajectory (references in ENU, SI units)."""

import math

import numpy as np
import pytest

from quadrnn_ros.common.trajectory import Hover, Lemniscate, make_trajectory, Reference, Trajectory

FD_STEP = 1e-4  # s, central finite-difference step
FD_TOL = 1e-6   # absolute tolerance of the analytic derivatives against finite differences
START = 3.0     # s
RAMP = 4.0      # s
PERIOD = 8.0    # s


def _lemniscate():
    return Lemniscate(amplitude=2.5, period=PERIOD, altitude=1.5, centre=(0.5, -1.0), yaw=0.3,
                      start_time=START, ramp_time=RAMP)


def _times():
    before = np.linspace(START - 2.0, START - 0.01, 5)
    ramp = np.linspace(START + 0.01, START + RAMP - 0.01, 23)
    after = np.linspace(START + RAMP + 0.01, START + RAMP + 2.5 * PERIOD, 23)
    return np.concatenate([before, ramp, after])


@pytest.mark.parametrize('field,derivative', [('position', 'velocity'),
                                              ('velocity', 'acceleration'),
                                              ('acceleration', 'jerk')])
def test_lemniscate_derivatives_match_finite_differences(field, derivative):
    traj = _lemniscate()
    worst = 0.0
    for t in _times():
        ahead = getattr(traj.sample(t + FD_STEP), field)
        behind = getattr(traj.sample(t - FD_STEP), field)
        numeric = (ahead - behind) / (2.0 * FD_STEP)
        analytic = getattr(traj.sample(t), derivative)
        worst = max(worst, float(np.abs(numeric - analytic).max()))
    assert worst < FD_TOL


def test_lemniscate_derivatives_are_not_trivially_zero():
    # Guards the finite-difference test against a trajectory that never moves.
    ref = _lemniscate().sample(START + RAMP + 1.0)
    for name in ('velocity', 'acceleration', 'jerk'):
        assert np.abs(getattr(ref, name)[:2]).max() > 0.05


@pytest.mark.parametrize('boundary', [START, START + RAMP])
def test_lemniscate_is_continuous_up_to_jerk_at_ramp_boundaries(boundary):
    traj = _lemniscate()
    eps = 1e-7
    before, after = traj.sample(boundary - eps), traj.sample(boundary + eps)
    for name in ('position', 'velocity', 'acceleration', 'jerk'):
        np.testing.assert_allclose(getattr(before, name), getattr(after, name), atol=1e-5,
                                   err_msg=name)


def test_lemniscate_phase_rate_ramps_from_zero_to_omega():
    traj = _lemniscate()
    assert traj.phase(START) == (0.0, 0.0, 0.0, 0.0)
    s_mid, sd_mid, _, _ = traj.phase(START + 0.5 * RAMP)
    assert sd_mid == pytest.approx(0.5 * traj.omega)
    s_end, sd_end, sdd_end, sddd_end = traj.phase(START + RAMP)
    assert s_end == pytest.approx(0.5 * traj.omega * RAMP)
    assert (sd_end, sdd_end, sddd_end) == pytest.approx((traj.omega, 0.0, 0.0))
    assert traj.omega == pytest.approx(2.0 * math.pi / PERIOD)
    assert 0.0 < s_mid < s_end


def test_lemniscate_hovers_at_centre_before_start():
    traj = _lemniscate()
    for t in (-100.0, 0.0, START - 1e-9, START):
        ref = traj.sample(t)
        np.testing.assert_array_equal(ref.position, [0.5, -1.0, 1.5])
        for name in ('velocity', 'acceleration', 'jerk'):
            np.testing.assert_array_equal(getattr(ref, name), np.zeros(3))
        assert ref.yaw == 0.3
        assert ref.yaw_rate == 0.0
        assert ref.yaw_acceleration == 0.0


def test_lemniscate_repeats_after_one_period():
    traj = _lemniscate()
    for t in (START + RAMP, START + RAMP + 1.3, START + RAMP + 5.7):
        now, later = traj.sample(t), traj.sample(t + PERIOD)
        for name in ('position', 'velocity', 'acceleration', 'jerk'):
            np.testing.assert_allclose(getattr(later, name), getattr(now, name), atol=1e-9)


def test_lemniscate_shape_follows_gerono_formula():
    traj = _lemniscate()
    for t in (START + RAMP + 0.7, START + RAMP + 3.1):
        s = traj.phase(t)[0]
        ref = traj.sample(t)
        np.testing.assert_allclose(
            ref.position, [0.5 + 2.5 * math.sin(s), -1.0 + 1.25 * math.sin(2.0 * s), 1.5])
        assert ref.velocity[2] == 0.0


def test_lemniscate_with_zero_ramp_starts_at_full_speed():
    traj = Lemniscate(period=10.0, ramp_time=0.0, start_time=1.0)
    assert traj.phase(1.5)[:2] == pytest.approx((0.5 * traj.omega, traj.omega))
    assert traj.sample(1.0 + 1e-9).velocity[0] == pytest.approx(2.0 * traj.omega, rel=1e-6)


def test_lemniscate_path_is_one_closed_loop():
    traj = _lemniscate()
    path = traj.path(101)
    assert path.shape == (101, 3)
    np.testing.assert_allclose(path[0], path[-1], atol=1e-12)
    np.testing.assert_allclose(path[0], [0.5, -1.0, 1.5])
    np.testing.assert_allclose(path[:, 2], 1.5)
    assert path[:, 0].max() == pytest.approx(0.5 + 2.5)
    assert path[:, 0].min() == pytest.approx(0.5 - 2.5)
    assert path[:, 1].max() == pytest.approx(-1.0 + 1.25, abs=1e-2)
    # Every sampled point of the trajectory lies on the path's curve.
    sample = traj.sample(START + RAMP + 2.0).position
    assert np.linalg.norm(traj.path(20001) - sample, axis=1).min() < 1e-3


@pytest.mark.parametrize('n', [1, 0, -3, 2.5, True, 'ten'])
def test_lemniscate_path_rejects_bad_n(n):
    with pytest.raises(ValueError, match='n must'):
        _lemniscate().path(n)


@pytest.mark.parametrize('kwargs,field', [
    ({'amplitude': 0.0}, 'amplitude'),
    ({'amplitude': -1.0}, 'amplitude'),
    ({'amplitude': float('nan')}, 'amplitude'),
    ({'period': 0.0}, 'period'),
    ({'period': float('inf')}, 'period'),
    ({'ramp_time': -0.1}, 'ramp_time'),
    ({'altitude': float('nan')}, 'altitude'),
    ({'centre': (0.0, 0.0, 0.0)}, 'centre'),
    ({'centre': (0.0, float('inf'))}, 'centre'),
    ({'yaw': 'north'}, 'yaw'),
    ({'start_time': None}, 'start_time'),
])
def test_lemniscate_rejects_bad_inputs(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Lemniscate(**kwargs)


@pytest.mark.parametrize('t', [float('nan'), float('inf'), None])
def test_sample_rejects_non_finite_time(t):
    for traj in (_lemniscate(), Hover((0.0, 0.0, 1.0))):
        with pytest.raises(ValueError, match='t must'):
            traj.sample(t)


def test_hover_is_constant():
    hover = Hover([1.0, 2.0, 3.0], yaw=0.5)
    first = hover.sample(0.0)
    for t in (-5.0, 1.0, 1e6):
        ref = hover.sample(t)
        np.testing.assert_array_equal(ref.position, [1.0, 2.0, 3.0])
        for name in ('velocity', 'acceleration', 'jerk'):
            np.testing.assert_array_equal(getattr(ref, name), np.zeros(3))
        assert ref.yaw == 0.5
        np.testing.assert_array_equal(ref.position, first.position)
    assert hover.duration is None
    assert isinstance(hover, Trajectory)


def test_hover_reference_cannot_be_mutated():
    position = np.array([1.0, 2.0, 3.0])
    hover = Hover(position)
    position[0] = 99.0  # the caller's array is copied
    ref = hover.sample(0.0)
    assert ref.position[0] == 1.0
    with pytest.raises(ValueError):
        ref.position[0] = 5.0


@pytest.mark.parametrize('position', [(1.0, 2.0), (1.0, 2.0, 3.0, 4.0), (0.0, float('nan'), 1.0),
                                      [[1.0, 2.0, 3.0]], 'abc'])
def test_hover_rejects_bad_position(position):
    with pytest.raises(ValueError, match='position'):
        Hover(position)


def test_hover_rejects_bad_yaw():
    with pytest.raises(ValueError, match='yaw'):
        Hover((0.0, 0.0, 1.0), yaw=float('inf'))


def test_reference_validates_fields():
    zero = np.zeros(3)
    ref = Reference(zero, zero, zero, zero, 0.1)
    assert ref.yaw_rate == 0.0 and ref.yaw_acceleration == 0.0
    with pytest.raises(ValueError, match='jerk'):
        Reference(zero, zero, zero, np.zeros(2), 0.0)
    with pytest.raises(ValueError, match='acceleration'):
        Reference(zero, zero, [0.0, float('nan'), 0.0], zero, 0.0)
    with pytest.raises(ValueError, match='yaw_rate'):
        Reference(zero, zero, zero, zero, 0.0, yaw_rate=float('nan'))


def test_make_trajectory_builds_hover():
    config = {'shape': 'hover', 'position': [1, 1, 1], 'yaw': 0.5}
    traj = make_trajectory(config)
    assert isinstance(traj, Hover)
    np.testing.assert_array_equal(traj.sample(2.0).position, [1.0, 1.0, 1.0])
    assert traj.sample(2.0).yaw == 0.5
    assert config == {'shape': 'hover', 'position': [1, 1, 1], 'yaw': 0.5}


def test_make_trajectory_builds_lemniscate():
    traj = make_trajectory({'shape': 'lemniscate', 'amplitude': 3.0, 'period': 12.0,
                            'centre': [1.0, 2.0], 'ramp_time': 0.0})
    assert isinstance(traj, Lemniscate)
    assert traj.amplitude == 3.0 and traj.period == 12.0
    np.testing.assert_array_equal(traj.centre, [1.0, 2.0])
    assert traj.altitude == 2.0  # default kept


@pytest.mark.parametrize('config,match', [
    ({'shape': 'spiral'}, 'shape'),
    ({'shape': ['hover']}, 'shape'),
    ({'amplitude': 2.0}, 'shape'),
    ({'shape': 'lemniscate', 'amplitud': 2.0}, 'amplitud'),
    ({'shape': 'hover', 'position': [0, 0, 1], 'period': 3.0}, 'period'),
    ({'shape': 'hover'}, 'position'),
    ({'shape': 'lemniscate', 'period': -1.0}, 'period'),
    ([('shape', 'hover')], 'config'),
])
def test_make_trajectory_rejects_bad_config(config, match):
    with pytest.raises(ValueError, match=match):
        make_trajectory(config)


# -- circle and heading along the path -------------------------------------------------------
def _circle(heading='fixed'):
    from quadrnn_ros.common.trajectory import Circle
    return Circle(radius=1.5, period=PERIOD, altitude=1.5, centre=(0.5, -1.0), yaw=0.3,
                  start_time=START, ramp_time=RAMP, heading=heading)


def _paths():
    return [_circle(), _circle('path'),
            Lemniscate(amplitude=2.5, period=PERIOD, centre=(0.5, -1.0), yaw=0.3,
                       start_time=START, ramp_time=RAMP, heading='path')]


@pytest.mark.parametrize('field,derivative', [('position', 'velocity'),
                                              ('velocity', 'acceleration'),
                                              ('acceleration', 'jerk'),
                                              ('yaw', 'yaw_rate'),
                                              ('yaw_rate', 'yaw_acceleration')])
def test_circle_and_heading_derivatives_match_finite_differences(field, derivative):
    for traj in _paths():
        worst = 0.0
        for t in _times():
            ahead = np.atleast_1d(getattr(traj.sample(t + FD_STEP), field))
            behind = np.atleast_1d(getattr(traj.sample(t - FD_STEP), field))
            step = ahead - behind
            if field == 'yaw':
                step = (step + math.pi) % (2.0 * math.pi) - math.pi
            numeric = step / (2.0 * FD_STEP)
            analytic = np.atleast_1d(getattr(traj.sample(t), derivative))
            worst = max(worst, float(np.abs(numeric - analytic).max()))
        assert worst < 1e-5, repr(traj)


def test_circle_geometry_start_and_heading():
    traj = _circle('path')
    for t in np.linspace(0.0, 40.0, 81):
        ref = traj.sample(t)
        assert math.hypot(ref.position[0] - 0.5, ref.position[1] + 1.0) == pytest.approx(1.5)
        assert ref.position[2] == 1.5
        speed = math.hypot(*ref.velocity[:2])
        if speed > 1e-3:   # the nose points along the velocity (plus the 0.3 rad offset)
            direction = math.atan2(ref.velocity[1], ref.velocity[0]) + 0.3
            assert math.cos(ref.yaw - direction) == pytest.approx(1.0)
    start = traj.sample(0.0)
    np.testing.assert_allclose(start.position, [2.0, -1.0, 1.5])
    assert start.yaw == pytest.approx(math.pi / 2 + 0.3) and start.yaw_rate == 0.0
    full = traj.sample(START + RAMP + 1.0)
    assert math.hypot(*full.velocity[:2]) == pytest.approx(1.5 * 2 * math.pi / PERIOD)
    assert full.yaw_rate == pytest.approx(2 * math.pi / PERIOD)
    assert _circle().sample(START + RAMP + 1.0).yaw == 0.3


def test_heading_lemniscate_peak_yaw_rate():
    traj = Lemniscate(period=25.0, start_time=0.0, ramp_time=0.0, heading='path')
    rates = [abs(traj.sample(t).yaw_rate) for t in np.linspace(0.0, 25.0, 5001)]
    assert max(rates) == pytest.approx(3.17 * 2 * math.pi / 25.0, rel=0.01)   # ~0.8 rad/s
    assert traj.sample(-1.0).yaw == pytest.approx(math.pi / 4)   # tangent at the centre


def test_make_trajectory_builds_circle_and_refuses_bad_heading():
    traj = make_trajectory({'shape': 'circle', 'radius': 2.0, 'period': 10.0,
                            'heading': 'path'})
    assert traj.radius == 2.0 and traj.heading == 'path'
    assert traj.path(5).shape == (5, 3)
    with pytest.raises(ValueError, match='heading'):
        make_trajectory({'shape': 'lemniscate', 'heading': 'sideways'})
    with pytest.raises(ValueError, match='radius'):
        make_trajectory({'shape': 'circle', 'radius': 0.0})
    with pytest.raises(ValueError, match='amplitude'):
        make_trajectory({'shape': 'circle', 'amplitude': 1.0})


def test_trajectory_node_offers_circle_and_heading():
    from quadrnn_ros.nodes import trajectory_node
    values = {name: spec[0] for name, spec in trajectory_node.PARAMETERS.items()}
    values.update({'shape': 'circle', 'radius': 1.5, 'period': 8.0, 'heading': 'path'})
    traj = trajectory_node.build_trajectory(values)
    assert traj.radius == 1.5 and traj.heading == 'path'
    values['heading'] = 'backwards'
    with pytest.raises(ValueError, match='heading'):
        trajectory_node.build_trajectory(values)
