"""Tests of quadrnn_ros.plant.disturbance, .dryden and .model_error (ENU frame, SI units)."""

import math

import numpy as np
import pytest

from quadrnn_ros.plant import disturbance, dryden
from quadrnn_ros.plant.disturbance import (DrydenTurbulence, GustStep, SinusoidalDisturbance, Wind,
                                           wind_from_speed_direction)
from quadrnn_ros.plant.model_error import ModelError

SIGMA = (1.0, 0.7, 0.4)        # m/s
LENGTH = (2.0, 1.2, 0.4)       # m
AIRSPEED = 40.0                # m/s: correlation times L/V of 0.05, 0.03, 0.01 s
STATIONARY_P = np.array([[0.5, 0.25], [0.25, 0.25]])  # unit second-order filter state


def _run(turbulence, dt, steps, airspeed=AIRSPEED):
    out = np.empty((steps, 3))
    for k in range(steps):
        out[k] = turbulence.step(dt, airspeed)
    return out


@pytest.fixture(scope='module', params=[(1e-3, 100_000), (1e-2, 30_000)], ids=['1ms', '10ms'])
def long_run(request):
    dt, steps = request.param
    return dt, _run(DrydenTurbulence(SIGMA, LENGTH, seed=7), dt, steps)


def test_sinusoid_values_at_known_times():
    dist = SinusoidalDisturbance()
    np.testing.assert_allclose(dist.translational(0.0), np.zeros(3), atol=1e-15)
    quarter = math.pi / (2.0 * 0.6)
    np.testing.assert_allclose(dist.translational(quarter), [0.2, 0.2, 0.2])
    np.testing.assert_allclose(dist.rotational(3.0 * quarter), [-0.2, -0.2, -0.2])
    np.testing.assert_allclose(dist.rotational(1.0), np.full(3, 0.2 * math.sin(0.6)))


def test_sinusoid_can_be_disabled_per_subsystem():
    dist = SinusoidalDisturbance(amplitude=0.5, omega=2.0, translational=False)
    np.testing.assert_array_equal(dist.translational(0.7), np.zeros(3))
    np.testing.assert_allclose(dist.rotational(0.7), np.full(3, 0.5 * math.sin(1.4)))
    assert not dist.translational_enabled and dist.rotational_enabled
    off = SinusoidalDisturbance(rotational=False)
    np.testing.assert_array_equal(off.rotational(0.7), np.zeros(3))


@pytest.mark.parametrize('kwargs,field', [({'amplitude': -0.1}, 'amplitude'),
                                          ({'omega': float('nan')}, 'omega'),
                                          ({'translational': 1}, 'translational'),
                                          ({'rotational': 'yes'}, 'rotational')])
def test_sinusoid_rejects_bad_inputs(kwargs, field):
    with pytest.raises(ValueError, match=field):
        SinusoidalDisturbance(**kwargs)
    with pytest.raises(ValueError, match='t must'):
        SinusoidalDisturbance().translational(float('inf'))


def test_dryden_stationary_std_matches_sigma(long_run):
    dt, gusts = long_run
    np.testing.assert_allclose(gusts.std(axis=0), SIGMA, rtol=0.1, err_msg=f'dt={dt}')


def test_dryden_mean_is_near_zero(long_run):
    _, gusts = long_run
    assert (np.abs(gusts.mean(axis=0)) < 0.15 * np.array(SIGMA)).all()


def test_dryden_autocorrelation_matches_the_dryden_spectrum(long_run):
    # Dryden correlations at a separation xi = V tau: R_u = exp(-xi / L_u),
    # R_v = R_w = (1 - xi / (2 L)) exp(-xi / L); checked at xi = L, where they are e^-1, e^-1 / 2.
    dt, gusts = long_run
    expected = (math.exp(-1.0), 0.5 * math.exp(-1.0), 0.5 * math.exp(-1.0))
    for axis, length in enumerate(LENGTH):
        lag = round(length / AIRSPEED / dt)
        x = gusts[:, axis] - gusts[:, axis].mean()
        corr = float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))
        assert corr == pytest.approx(expected[axis], abs=0.05), (dt, axis)


@pytest.mark.parametrize('lam', [1e-7, 1e-4, 0.01, 0.2, 0.25, 0.26, 1.0, 7.0])
def test_dryden_discretisation_preserves_the_stationary_covariance(lam):
    # Exactness: the stationary covariance of the continuous filter is a fixed point
    # of the discrete recursion, whatever the step; this is what makes sigma dt-independent.
    phi, gain = dryden.first_order_coefficients(lam)
    assert phi * phi + gain * gain == pytest.approx(1.0, rel=1e-12)
    e, lam_e, l11, l21, l22 = dryden.second_order_coefficients(lam)
    transition = np.array([[e, 0.0], [lam_e, e]])
    chol = np.array([[l11, 0.0], [l21, l22]])
    fixed = transition @ STATIONARY_P @ transition.T + chol @ chol.T
    np.testing.assert_allclose(fixed, STATIONARY_P, rtol=1e-10, atol=1e-15)
    # Small steps approach the Euler-Maruyama noise covariance [[lam, lam^2/2], [., lam^3/3]].
    if lam <= 1e-4:
        noise = chol @ chol.T
        np.testing.assert_allclose(np.diag(noise), [lam, lam ** 3 / 3.0], rtol=1e-3)
        assert noise[0, 1] == pytest.approx(lam ** 2 / 2.0, rel=1e-3)


def test_dryden_output_row_has_unit_variance():
    row = np.array([math.sqrt(3.0), 1.0 - math.sqrt(3.0)])
    assert row @ STATIONARY_P @ row == pytest.approx(1.0)


def test_dryden_is_deterministic_given_the_seed():
    first = _run(DrydenTurbulence(SIGMA, LENGTH, seed=3), 1e-3, 600)
    again = _run(DrydenTurbulence(SIGMA, LENGTH, seed=3), 1e-3, 600)
    other = _run(DrydenTurbulence(SIGMA, LENGTH, seed=4), 1e-3, 600)
    np.testing.assert_array_equal(first, again)
    assert np.abs(first - other).max() > 0.1


def test_dryden_reset_replays_the_sequence():
    turbulence = DrydenTurbulence(SIGMA, LENGTH, seed=11)
    first = _run(turbulence, 1e-3, 300)
    turbulence.reset()
    np.testing.assert_array_equal(_run(turbulence, 1e-3, 300), first)


def test_dryden_floors_the_airspeed():
    slow = _run(DrydenTurbulence(SIGMA, LENGTH, seed=5, airspeed_floor=2.0), 1e-2, 50, 0.0)
    floor = _run(DrydenTurbulence(SIGMA, LENGTH, seed=5, airspeed_floor=2.0), 1e-2, 50, 2.0)
    faster = _run(DrydenTurbulence(SIGMA, LENGTH, seed=5, airspeed_floor=2.0), 1e-2, 50, 8.0)
    np.testing.assert_array_equal(slow, floor)
    assert np.abs(faster - floor).max() > 1e-3


def test_dryden_zero_sigma_axis_is_silent():
    gusts = _run(DrydenTurbulence((1.0, 0.0, 0.5), LENGTH), 1e-2, 100)
    np.testing.assert_array_equal(gusts[:, 1], 0.0)
    assert np.abs(gusts[:, 0]).max() > 0.0


@pytest.mark.parametrize('kwargs,field', [
    ({'sigma': (1.0, -1.0, 1.0)}, 'sigma'),
    ({'sigma': (1.0, 1.0)}, 'sigma'),
    ({'length_scale': (1.0, 0.0, 1.0)}, 'length_scale'),
    ({'length_scale': (1.0, float('nan'), 1.0)}, 'length_scale'),
    ({'airspeed_floor': 0.0}, 'airspeed_floor'),
    ({'seed': -1}, 'seed'),
    ({'seed': 1.5}, 'seed'),
    ({'airspeed_rtol': -0.1}, 'airspeed_rtol'),
])
def test_dryden_rejects_bad_parameters(kwargs, field):
    args = {'sigma': SIGMA, 'length_scale': LENGTH}
    args.update(kwargs)
    with pytest.raises(ValueError, match=field):
        DrydenTurbulence(**args)


@pytest.mark.parametrize('dt,airspeed,field', [(0.0, 1.0, 'dt'), (float('nan'), 1.0, 'dt'),
                                               (1e-3, -1.0, 'airspeed'),
                                               (1e-3, float('inf'), 'airspeed')])
def test_dryden_step_rejects_bad_inputs(dt, airspeed, field):
    with pytest.raises(ValueError, match=field):
        DrydenTurbulence(SIGMA, LENGTH).step(dt, airspeed)


def test_low_altitude_defaults_formulas():
    # At 1000 ft the low-altitude model meets the isotropic one: L = 1000 ft, equal sigmas.
    sigma, length = DrydenTurbulence.low_altitude_defaults(304.8, 10.0)
    np.testing.assert_allclose(sigma, [1.0, 1.0, 1.0])
    np.testing.assert_allclose(length, [304.8, 304.8, 304.8])
    # At 100 ft: L_w = h, L_u = h / (0.177 + 0.0823)^1.2, sigma_u = sigma_w / (...)^0.4.
    sigma, length = DrydenTurbulence.low_altitude_defaults(30.48, 10.0)
    base = 0.177 + 0.000823 * 100.0
    np.testing.assert_allclose(length, [30.48 / base ** 1.2, 30.48 / base ** 1.2, 30.48])
    np.testing.assert_allclose(sigma, [1.0 / base ** 0.4, 1.0 / base ** 0.4, 1.0])
    assert sigma[0] > sigma[2] and length[0] > length[2]


def test_low_altitude_defaults_clamp_below_ten_feet():
    at_ground = DrydenTurbulence.low_altitude_defaults(0.0, 2.85)
    at_ten_feet = DrydenTurbulence.low_altitude_defaults(3.048, 2.85)
    for ground, ten in zip(at_ground, at_ten_feet):
        np.testing.assert_allclose(ground, ten)
    assert at_ground[1][2] == pytest.approx(3.048)
    assert at_ground[0][2] == pytest.approx(0.285)


@pytest.mark.parametrize('altitude,speed,field', [(-1.0, 3.0, 'altitude_m'),
                                                  (400.0, 3.0, 'altitude_m'),
                                                  (10.0, -3.0, 'wind_speed_at_6m'),
                                                  (10.0, float('nan'), 'wind_speed_at_6m')])
def test_low_altitude_defaults_reject_bad_inputs(altitude, speed, field):
    with pytest.raises(ValueError, match=field):
        DrydenTurbulence.low_altitude_defaults(altitude, speed)


def test_from_low_altitude_builds_a_model():
    turbulence = DrydenTurbulence.from_low_altitude(2.0, 2.85, seed=2)
    sigma, length = DrydenTurbulence.low_altitude_defaults(2.0, 2.85)
    np.testing.assert_array_equal(turbulence.sigma, sigma)
    np.testing.assert_array_equal(turbulence.length_scale, length)
    assert turbulence.seed == 2


def test_wind_direction_helper():
    speed = 2.85
    np.testing.assert_allclose(wind_from_speed_direction(speed, 225.0),
                               [-speed / math.sqrt(2.0), -speed / math.sqrt(2.0), 0.0])
    np.testing.assert_allclose(wind_from_speed_direction(1.0, 90.0), [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(wind_from_speed_direction(1.0, 0.0), [1.0, 0.0, 0.0])
    paper = wind_from_speed_direction(disturbance.PAPER_WIND_SPEED_MPS,
                                      disturbance.PAPER_WIND_BLOWING_TOWARDS_DEG)
    assert np.linalg.norm(paper) == pytest.approx(2.85)
    assert paper[0] < 0.0 and paper[1] < 0.0
    with pytest.raises(ValueError, match='speed_mps'):
        wind_from_speed_direction(-1.0, 0.0)
    with pytest.raises(ValueError, match='blowing_towards_deg'):
        wind_from_speed_direction(1.0, float('nan'))


def test_steady_wind_returns_the_mean():
    wind = Wind(mean=(1.0, -2.0, 0.1))
    for _ in range(3):
        np.testing.assert_array_equal(wind.step(1e-3, np.zeros(3), np.ones(3)), [1.0, -2.0, 0.1])
    np.testing.assert_array_equal(Wind().step(1e-2, (0, 0, 0), (0, 0, 0)), np.zeros(3))


@pytest.mark.parametrize('azimuth', [0.0, 90.0, 225.0])
def test_wind_rotates_gusts_from_the_mean_wind_axes(azimuth):
    mean = wind_from_speed_direction(3.0, azimuth)
    wind = Wind(mean, DrydenTurbulence(SIGMA, LENGTH, seed=9))
    twin = DrydenTurbulence(SIGMA, LENGTH, seed=9)
    velocity = np.array([1.0, 0.5, -0.2])
    airspeed = float(np.linalg.norm(velocity - mean))
    c, s = math.cos(math.radians(azimuth)), math.sin(math.radians(azimuth))
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    for _ in range(20):
        total = wind.step(1e-2, np.zeros(3), velocity)
        np.testing.assert_allclose(total - mean, rotation @ twin.step(1e-2, airspeed),
                                   atol=1e-12)


def test_wind_reset_replays_the_turbulence():
    wind = Wind((1.0, 0.0, 0.0), DrydenTurbulence(SIGMA, LENGTH, seed=1))
    first = [wind.step(1e-3, np.zeros(3), np.zeros(3)) for _ in range(50)]
    wind.reset()
    again = [wind.step(1e-3, np.zeros(3), np.zeros(3)) for _ in range(50)]
    np.testing.assert_array_equal(first, again)
    assert np.std(np.array(first)[:, 0]) > 0.0


@pytest.mark.parametrize('dt,position,velocity,field', [
    (0.0, (0, 0, 0), (0, 0, 0), 'dt'),
    (1e-3, (0, 0), (0, 0, 0), 'position'),
    (1e-3, (0, 0, 0), (0, 0, 0, 0), 'velocity'),
    (1e-3, (0, 0, 0), (0, float('nan'), 0), 'velocity'),
])
def test_wind_step_rejects_bad_inputs(dt, position, velocity, field):
    wind = Wind((1.0, 0.0, 0.0), DrydenTurbulence(SIGMA, LENGTH))
    with pytest.raises(ValueError, match=field):
        wind.step(dt, position, velocity)


def test_wind_rejects_bad_construction():
    with pytest.raises(ValueError, match='mean'):
        Wind(mean=(1.0, 2.0))
    with pytest.raises(ValueError, match='turbulence'):
        Wind(turbulence='dryden')


def test_gust_step():
    gust = GustStep(2.0, (1.0, -1.0, 0.5))
    np.testing.assert_array_equal(gust.velocity(1.999), np.zeros(3))
    np.testing.assert_array_equal(gust.velocity(2.0), [1.0, -1.0, 0.5])
    np.testing.assert_array_equal(gust.velocity(50.0), [1.0, -1.0, 0.5])
    gust.velocity(3.0)[0] = 100.0  # a returned array is the caller's own
    assert gust.velocity(3.0)[0] == 1.0
    with pytest.raises(ValueError, match='delta'):
        GustStep(0.0, (1.0, 2.0))
    with pytest.raises(ValueError, match='start_time'):
        GustStep(float('nan'), (1.0, 2.0, 3.0))


def test_model_error_applies_the_factors():
    error = ModelError()
    assert error.apply(2.0, 'mass') == pytest.approx(1.6)
    assert isinstance(error.apply(2.0, 'mass'), float)
    inertia = np.array([1.25, 1.25, 2.5])
    np.testing.assert_allclose(error.apply(inertia, 'inertia'), [1.0, 1.0, 2.0])
    np.testing.assert_array_equal(inertia, [1.25, 1.25, 2.5])  # input untouched
    custom = ModelError(mass=0.1, inertia=0.0, damping=-0.5)
    assert custom.apply(2.0, 'mass') == pytest.approx(2.2)
    assert custom.apply(3.0, 'inertia') == 3.0
    np.testing.assert_allclose(custom.apply([0.01, 0.012], 'damping'), [0.005, 0.006])


@pytest.mark.parametrize('field,value', [('mass', -1.0), ('inertia', -1.5),
                                         ('damping', float('nan'))])
def test_model_error_rejects_bad_factors(field, value):
    with pytest.raises(ValueError, match=field):
        ModelError(**{field: value})


def test_model_error_rejects_bad_apply_arguments():
    with pytest.raises(ValueError, match='kind'):
        ModelError().apply(1.0, 'length')
    with pytest.raises(ValueError, match='value'):
        ModelError().apply(float('inf'), 'mass')
    with pytest.raises(ValueError, match='value'):
        ModelError().apply([1.0, float('nan')], 'inertia')
