"""Tests of quadrnn_ros.control.rnn: Jacobians, update laws, safeguards, initialisation.

The observer maps an input x (3,) (the subsystem error e2 [m/s] or e4 [rad/s]) to an
estimate D_hat (3,) of the lumped uncertainty. The laws written out here follow
``shared/method-notes.md`` (paper eq. 30-31, 40) independently of the module's vectorised
code: plain loops over neurons i and inputs j.

Every test runs once per backend (the compiled kernel ``_rnn_kernel.c`` and the numpy
reference); ``test_rnn_backends.py`` compares the two with each other tick by tick.
"""

import math

import numpy as np
import pytest

from quadrnn_ros.control import rnn
from quadrnn_ros.control.rnn import RNNConfig, RNNObserver

JAC_RTOL = 1e-5     # relative error allowed between analytic and finite-difference Jacobians
FD_REL_STEP = 1e-6  # central-difference step, relative to max(1, |parameter|)


@pytest.fixture(autouse=True, params=rnn.BACKENDS)
def backend(request, monkeypatch):
    """Make new observers use one backend by default (each test runs once per backend)."""
    monkeypatch.setattr(rnn, 'DEFAULT_BACKEND', request.param)
    return request.param


def _randomised(neurons, seed):
    """Return an observer at a generic point: random b, c, w and a non-zero exh."""
    rng = np.random.default_rng(1000 + seed)
    obs = RNNObserver(RNNConfig(neurons=neurons, seed=seed))
    obs.b = rng.uniform(0.5, 2.5, size=(neurons, 3))
    obs.c = rng.uniform(-1.0, 1.0, size=(neurons, 3))
    obs.w = rng.uniform(-1.0, 1.0, size=3)
    # One estimate/update with adaptation off sets exh = H(x0) without touching the weights.
    obs.estimate(rng.uniform(-1.0, 1.0, size=3))
    obs.update(np.zeros(3), 0.01, adapt=False)
    assert np.all(obs.exh > 0.0)
    x = rng.uniform(-1.0, 1.0, size=3)
    return obs, x


def _reference_forward(obs, x):
    """z, h by loops (method notes: z_ij = x_j + w_j exh_i - c_ij, h_i = exp(-net_i))."""
    n = obs.config.neurons
    z = np.zeros((n, 3))
    h = np.zeros(n)
    for i in range(n):
        net = 0.0
        for j in range(3):
            z[i, j] = x[j] + obs.w[j] * obs.exh[i] - obs.c[i, j]
            net += z[i, j] ** 2 / obs.b[i, j] ** 2
        h[i] = math.exp(-net)
    return z, h


def _assert_close(analytic, numeric, what):
    scale = np.abs(analytic).max()
    assert scale > 1e-6, f'{what}: Jacobian too small to be a meaningful test'
    # Entries below 1e-6 of the largest one are compared in absolute terms (their relative
    # error is dominated by rounding); every other entry must be within JAC_RTOL relative.
    denom = np.maximum(np.abs(analytic), 1e-6 * scale)
    rel = np.abs(analytic - numeric) / denom
    assert rel.max() < JAC_RTOL, f'{what}: worst relative error {rel.max():.3e}'


@pytest.mark.parametrize('neurons,seed', [(1, 0), (1, 7), (3, 1), (5, 2), (20, 3), (20, 4)])
def test_jacobians_match_central_differences(neurons, seed):
    obs, x = _randomised(neurons, seed)
    d_b, d_c, d_w = obs.jacobians(x)
    assert d_b.shape == d_c.shape == d_w.shape == (neurons, 3)
    b, c, w = obs.b.copy(), obs.c.copy(), obs.w.copy()
    fd_b = np.zeros((neurons, 3))
    fd_c = np.zeros((neurons, 3))
    for i in range(neurons):
        for j in range(3):
            for name, base, out in (('b', b, fd_b), ('c', c, fd_c)):
                step = FD_REL_STEP * max(1.0, abs(base[i, j]))
                plus, minus = base.copy(), base.copy()
                plus[i, j] += step
                minus[i, j] -= step
                h_plus = obs.activations(x, **{name: plus})
                h_minus = obs.activations(x, **{name: minus})
                column = (h_plus - h_minus) / (2.0 * step)
                # b_ij and c_ij act on neuron i only.
                others = np.delete(column, i)
                assert np.all(others == 0.0), f'd h/d {name}[{i},{j}] leaks into other neurons'
                out[i, j] = column[i]
    fd_w = np.zeros((neurons, 3))
    for j in range(3):
        step = FD_REL_STEP * max(1.0, abs(w[j]))
        plus, minus = w.copy(), w.copy()
        plus[j] += step
        minus[j] -= step
        fd_w[:, j] = (obs.activations(x, w=plus) - obs.activations(x, w=minus)) / (2.0 * step)
    _assert_close(d_b, fd_b, 'dH/db')
    _assert_close(d_c, fd_c, 'dH/dc')
    _assert_close(d_w, fd_w, 'dH/dw')
    # The probes did not change the observer.
    assert np.array_equal(obs.b, b) and np.array_equal(obs.c, c) and np.array_equal(obs.w, w)


def test_jacobians_match_method_notes_formulas():
    obs, x = _randomised(4, 11)
    z, h = _reference_forward(obs, x)
    d_b, d_c, d_w = obs.jacobians(x)
    for i in range(4):
        for j in range(3):
            b2 = obs.b[i, j] ** 2
            assert d_c[i, j] == pytest.approx(2.0 * h[i] * z[i, j] / b2, rel=1e-12)
            assert d_b[i, j] == pytest.approx(2.0 * h[i] * z[i, j] ** 2 / (b2 * obs.b[i, j]),
                                              rel=1e-12)
            assert d_w[i, j] == pytest.approx(-2.0 * h[i] * z[i, j] * obs.exh[i] / b2,
                                              rel=1e-12)
    assert np.allclose(obs.activations(x), h, rtol=1e-13, atol=0.0)


@pytest.mark.parametrize('neurons', [1, 5, 20])
def test_one_update_step_equals_dt_times_the_laws(neurons):
    cfg = RNNConfig(neurons=neurons, eta_v=3.0, eta_b=0.7, eta_c=0.4, eta_w=0.9, eta_delta=2.5,
                    b_min=0.01, seed=5)
    obs, x = _randomised(neurons, 20 + neurons)
    obs.config = cfg  # rates of the law under test; weights stay the randomised ones
    rng = np.random.default_rng(neurons)
    obs.delta = rng.uniform(-0.5, 0.5, size=3)
    e = rng.uniform(-1.0, 1.0, size=3)  # a different vector from x: catches x/e mix-ups
    dt = 1e-3
    v0, b0, c0, w0, delta0 = (obs.v.copy(), obs.b.copy(), obs.c.copy(), obs.w.copy(),
                              obs.delta.copy())
    z, h = _reference_forward(obs, x)
    exh = obs.exh.copy()

    d_hat = obs.estimate(x)
    expected_d_hat = np.array([sum(v0[i, k] * h[i] for i in range(neurons)) for k in range(3)])
    assert np.allclose(d_hat, expected_d_hat, rtol=1e-12, atol=1e-15)
    returned = obs.update(e, dt)

    v_dot = np.zeros((neurons, 3))
    b_dot = np.zeros((neurons, 3))
    c_dot = np.zeros((neurons, 3))
    w_dot = np.zeros(3)
    for i in range(neurons):
        ve_i = sum(v0[i, k] * e[k] for k in range(3))
        for k in range(3):
            v_dot[i, k] = cfg.eta_v * h[i] * e[k]
        for j in range(3):
            b2 = b0[i, j] ** 2
            b_dot[i, j] = cfg.eta_b * (2.0 * h[i] * z[i, j] ** 2 / (b2 * b0[i, j])) * ve_i
            c_dot[i, j] = cfg.eta_c * (2.0 * h[i] * z[i, j] / b2) * ve_i
            w_dot[j] += cfg.eta_w * (-2.0 * h[i] * z[i, j] * exh[i] / b2) * ve_i
    delta_dot = cfg.eta_delta * e

    assert np.allclose(obs.v, v0 + dt * v_dot, rtol=0.0, atol=1e-14)
    assert np.allclose(obs.b, b0 + dt * b_dot, rtol=0.0, atol=1e-14)
    assert np.allclose(obs.c, c0 + dt * c_dot, rtol=0.0, atol=1e-14)
    assert np.allclose(obs.w, w0 + dt * w_dot, rtol=0.0, atol=1e-14)
    assert np.allclose(obs.delta, delta0 + dt * delta_dot, rtol=0.0, atol=1e-14)
    assert np.allclose(returned, obs.delta, rtol=0.0, atol=0.0)
    # Every law actually moved its weights (the comparison above is not vacuous).
    for before, after in ((v0, obs.v), (b0, obs.b), (c0, obs.c), (w0, obs.w)):
        assert np.abs(after - before).max() > 1e-9
    # The recurrent state is this tick's activations.
    assert np.allclose(obs.exh, h, rtol=1e-13, atol=0.0)


def test_adapt_false_freezes_weights_but_advances_exh():
    obs, x = _randomised(5, 3)
    obs.delta = np.array([0.1, -0.2, 0.3])
    before = [a.copy() for a in (obs.v, obs.b, obs.c, obs.w, obs.delta)]
    h = obs.activations(x)
    assert not np.allclose(h, obs.exh)
    obs.estimate(x)
    returned = obs.update(np.array([1.0, -2.0, 0.5]), 0.01, adapt=False)
    for old, new in zip(before, (obs.v, obs.b, obs.c, obs.w, obs.delta)):
        assert np.array_equal(old, new)
    assert np.array_equal(returned, before[4])
    assert np.allclose(obs.exh, h, rtol=1e-13, atol=0.0)


def test_update_without_estimate_is_refused():
    obs = RNNObserver()
    with pytest.raises(RuntimeError):
        obs.update(np.ones(3), 0.01)
    obs.estimate(np.zeros(3))
    obs.update(np.ones(3), 0.01)
    with pytest.raises(RuntimeError):  # one update per estimate
        obs.update(np.ones(3), 0.01)


@pytest.mark.parametrize('weight_bound', [math.inf, 10.0])
def test_widths_never_fall_below_the_floor(weight_bound):
    """A step that would push every width below b_min stops exactly at b_min.

    One neuron, e = -v: then (v e) = -|v|^2 < 0 and db_j = eta_b * 2 h z_j^2 / b^3 * (v e)
    is negative wherever z_j != 0, and large enough to overshoot the floor.
    """
    cfg = RNNConfig(neurons=1, eta_b=1e4, eta_v=0.0, eta_c=0.0, eta_w=0.0, b_init=0.31,
                    b_min=0.3, weight_bound=weight_bound, seed=2)
    obs = RNNObserver(cfg)
    x = obs.c[0] + np.array([0.1, -0.1, 0.05])  # z = x - c (exh = 0) away from zero
    obs.estimate(x)
    obs.update(-obs.v[0], 0.01)
    assert np.all(obs.b == cfg.b_min)
    rng = np.random.default_rng(0)
    for _ in range(200):
        obs.estimate(rng.uniform(-1.0, 1.0, size=3))
        obs.update(rng.uniform(-3.0, 3.0, size=3), 0.05)
        assert obs.b.min() >= cfg.b_min


def test_projection_bound_is_respected():
    cfg = RNNConfig(neurons=6, eta_v=200.0, eta_b=200.0, eta_c=200.0, eta_w=200.0,
                    eta_delta=200.0, weight_bound=3.0, seed=4)
    obs = RNNObserver(cfg)
    rng = np.random.default_rng(1)
    e = np.array([1.0, -1.0, 1.0])
    for _ in range(200):
        obs.estimate(rng.uniform(-0.5, 0.5, size=3))
        obs.update(e, 0.05)
        for arr in (obs.v, obs.c, obs.w, obs.delta):
            assert np.abs(arr).max() <= cfg.weight_bound
        assert obs.b.max() <= cfg.weight_bound and obs.b.min() >= cfg.b_min
    assert obs.max_abs_weight() == pytest.approx(cfg.weight_bound)
    assert np.allclose(np.abs(obs.delta), cfg.weight_bound)


@pytest.mark.parametrize('weight_bound', [math.inf, 10.0])
def test_delta_bound_holds_the_robust_term_inside_a_physical_bound(weight_bound):
    """Delta integrates a persistent error only up to delta_bound; the weights are not held."""
    cfg = RNNConfig(neurons=4, eta_delta=50.0, delta_bound=1.5, weight_bound=weight_bound,
                    seed=3)
    obs = RNNObserver(cfg)
    e = np.array([1.0, -2.0, 0.5])
    peak = 0.0
    for _ in range(100):
        obs.estimate(e)
        obs.update(e, 0.02)
        peak = max(peak, float(np.abs(obs.delta).max()))
    assert peak == pytest.approx(1.5)
    np.testing.assert_allclose(obs.delta, [1.5, -1.5, 1.5])
    assert np.abs(obs.v).max() > 1.5   # the RNN's own weights are not held by delta_bound


def test_delta_bound_must_be_positive():
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match='delta_bound'):
            RNNConfig(delta_bound=bad)


def test_without_projection_the_same_run_exceeds_the_bound():
    """Control experiment for the projection test: the laws alone do leave the box."""
    cfg = RNNConfig(neurons=6, eta_v=200.0, eta_b=200.0, eta_c=200.0, eta_w=200.0,
                    eta_delta=200.0, seed=4)
    obs = RNNObserver(cfg)
    rng = np.random.default_rng(1)
    for _ in range(200):
        obs.estimate(rng.uniform(-0.5, 0.5, size=3))
        obs.update(np.array([1.0, -1.0, 1.0]), 0.05)
    assert obs.max_abs_weight() > 3.0


def test_sigma_modification_pulls_towards_the_initial_weights():
    sigma, dt = 0.5, 0.01
    cfg = RNNConfig(neurons=4, eta_v=2.0, eta_b=3.0, eta_c=4.0, eta_w=5.0, eta_delta=6.0,
                    sigma=sigma, seed=9)
    obs = RNNObserver(cfg)
    initial = [a.copy() for a in (obs.v, obs.b, obs.c, obs.w, obs.delta)]
    rng = np.random.default_rng(2)
    offsets = [rng.uniform(0.2, 0.5, size=a.shape) * rng.choice([-1.0, 1.0], size=a.shape)
               for a in initial]
    obs.v, obs.b, obs.c, obs.w, obs.delta = (a + o for a, o in zip(initial, offsets))
    obs.estimate(np.array([0.3, -0.2, 0.1]))
    # With e = 0 the paper's laws are silent, so only the leak acts:
    # theta(t+dt) - theta_0 = (1 - dt sigma eta) (theta(t) - theta_0).
    obs.update(np.zeros(3), dt)
    rates = (cfg.eta_v, cfg.eta_b, cfg.eta_c, cfg.eta_w, cfg.eta_delta)
    for name, init, off, eta, now in zip('vbcwD', initial, offsets, rates,
                                         (obs.v, obs.b, obs.c, obs.w, obs.delta)):
        expected = init + (1.0 - dt * sigma * eta) * off
        assert np.allclose(now, expected, rtol=0.0, atol=1e-14), name
        assert np.abs(now - init).max() < np.abs(off).max()
    # Over many ticks the weights return to where they started.
    for _ in range(3000):
        obs.estimate(np.zeros(3))
        obs.update(np.zeros(3), dt)
    for init, now in zip(initial, (obs.v, obs.b, obs.c, obs.w, obs.delta)):
        assert np.abs(now - init).max() < 1e-3


def test_without_sigma_zero_error_changes_nothing():
    obs = RNNObserver(RNNConfig(neurons=4, seed=9))
    obs.v = obs.v + 0.3
    before = [a.copy() for a in (obs.v, obs.b, obs.c, obs.w, obs.delta)]
    obs.estimate(np.array([0.3, -0.2, 0.1]))
    obs.update(np.zeros(3), 0.01)
    for old, new in zip(before, (obs.v, obs.b, obs.c, obs.w, obs.delta)):
        assert np.array_equal(old, new)


def test_seeded_initialisation_is_reproducible_and_uniform():
    a = RNNObserver(RNNConfig(neurons=7, seed=42))
    b = RNNObserver(RNNConfig(neurons=7, seed=42))
    c = RNNObserver(RNNConfig(neurons=7, seed=43))
    for name in ('v', 'b', 'c', 'w'):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.v, c.v)
    assert a.v.shape == (7, 3) and a.c.shape == (7, 3) and a.w.shape == (3,)
    assert np.all(a.b == a.config.b_init)
    assert np.all(a.delta == 0.0) and np.all(a.exh == 0.0)

    big = RNNObserver(RNNConfig(neurons=4000, seed=1))
    sample = np.concatenate([big.v.ravel(), big.c.ravel()])
    assert sample.min() >= -1.0 and sample.max() <= 1.0
    assert sample.min() < -0.99 and sample.max() > 0.99
    # Uniform on [-1, 1]: mean 0, variance 1/3, and a flat histogram (10 bins, 2400 each).
    assert abs(sample.mean()) < 0.02
    assert sample.var() == pytest.approx(1.0 / 3.0, rel=0.03)
    counts, _ = np.histogram(sample, bins=10, range=(-1.0, 1.0))
    assert np.all(np.abs(counts - sample.size / 10) < 0.08 * sample.size / 10)

    half = RNNObserver(RNNConfig(neurons=500, init_range=0.5, seed=1))
    assert np.abs(half.v).max() <= 0.5 and np.abs(half.v).max() > 0.45


def test_reset_restores_the_initial_state():
    cfg = RNNConfig(neurons=5, seed=3)
    obs = RNNObserver(cfg)
    fresh = RNNObserver(cfg)
    x = np.array([0.2, -0.4, 0.1])
    first = obs.estimate(x)
    obs.update(x, 0.01)
    for _ in range(50):
        obs.estimate(x)
        obs.update(np.array([1.0, 1.0, -1.0]), 0.01)
    assert not np.array_equal(obs.v, fresh.v)
    obs.reset()
    for name in ('v', 'b', 'c', 'w', 'delta', 'exh'):
        assert np.array_equal(getattr(obs, name), getattr(fresh, name)), name
    assert np.array_equal(obs.estimate(x), first)
    with pytest.raises(RuntimeError):  # reset also drops a pending forward pass
        obs.reset()
        obs.update(x, 0.01)


@pytest.mark.parametrize('field,value', [
    ('neurons', 0), ('neurons', -3), ('neurons', 2.5),
    ('eta_v', -1.0), ('eta_b', -0.1), ('eta_c', -0.1), ('eta_w', -0.1), ('eta_delta', -1.0),
    ('eta_v', math.nan), ('sigma', -0.5), ('init_range', -1.0),
    ('b_min', 0.0), ('b_init', -1.0),
])
def test_config_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        RNNConfig(**{field: value})


@pytest.mark.parametrize('value', [math.inf, math.nan, '5'])
def test_non_finite_or_non_numeric_neurons_name_the_field(value):
    """A ROS-parameter or YAML value .inf, .nan or '5' is a ValueError naming neurons."""
    with pytest.raises(ValueError, match='neurons'):
        RNNConfig(neurons=value)


def test_b_init_below_b_min_is_refused():
    with pytest.raises(ValueError, match='b_init'):
        RNNConfig(b_init=0.1, b_min=0.2)


def test_weight_bound_must_exceed_the_initial_weights():
    with pytest.raises(ValueError, match='weight_bound'):
        RNNConfig(weight_bound=1.5, b_init=2.0)


def _one_law(law):
    rates = {'eta_v': 0.0, 'eta_b': 0.0, 'eta_c': 0.0, 'eta_w': 0.0, 'eta_delta': 0.0}
    rates[law] = 1.0
    return RNNConfig(neurons=6, b_min=0.01, seed=8, **rates)


@pytest.mark.parametrize('law', ['eta_v', 'eta_b', 'eta_c', 'eta_w'])
def test_each_law_moves_the_estimate_towards_the_error(law):
    """Lyapunov sign of each law on its own (eq. 41 with D_tilde = D - D_hat).

    With the error e equal to D - D_hat, a step of any single law, evaluated at the same
    input and recurrent state, must change D_hat along e: e . (D_hat+ - D_hat) > 0. A law
    with the wrong sign gives a negative product.
    """
    rng = np.random.default_rng(3)
    obs = RNNObserver(_one_law(law))
    obs.b = rng.uniform(0.5, 1.5, size=(6, 3))
    obs.estimate(rng.uniform(-1.0, 1.0, size=3))
    obs.update(np.zeros(3), 0.01)  # e = 0: no change, but exh becomes non-zero
    worst = math.inf
    for _ in range(20):
        x = rng.uniform(-1.0, 1.0, size=3)
        e = rng.uniform(-1.0, 1.0, size=3)
        exh = obs.exh.copy()
        before = obs.estimate(x)
        obs.update(e, 1e-4)
        obs.exh = exh  # same recurrent state: isolate the effect of the weight change
        after = obs.estimate(x)
        obs.update(np.zeros(3), 0.0)
        obs.exh = exh
        change = float(e @ (after - before))
        assert change > 0.0, f'{law}: e . dD_hat = {change}'
        worst = min(worst, change)
    assert worst > 1e-12


def test_observer_alone_learns_a_constant_disturbance():
    """Fixed input, error e = D - D_hat: V = 0.5 |D - D_hat|^2 falls at every tick.

    The first two ticks are left out of the monotonicity check: the recurrent state exh
    starts at zero, so D_hat changes there through exh, not through learning. The same loop
    with the error's sign flipped (a sign error in the laws) blows up.
    """
    d_true = np.array([0.8, -0.5, 1.2])
    x0 = np.array([0.3, -0.2, 0.1])
    cfg = RNNConfig(neurons=5, eta_delta=0.0, seed=2)

    def run(sign, ticks=3000, dt=1e-3):
        obs = RNNObserver(cfg)
        history = []
        for _ in range(ticks):
            e = d_true - obs.estimate(x0)
            history.append(0.5 * float(e @ e))
            obs.update(sign * e, dt)
        return np.array(history), obs

    v_hist, obs = run(+1.0)
    assert v_hist[0] > 1.0
    assert np.all(np.diff(v_hist[2:]) <= 1e-12), 'V increased along the toy loop'
    assert v_hist[-1] < 1e-8 * v_hist[0]
    assert np.all(np.isfinite(obs.v)) and obs.b.min() >= cfg.b_min
    wrong, _ = run(-1.0, ticks=500)
    assert wrong[-1] > 100.0 * wrong[0]


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_observer_in_an_error_loop_removes_a_constant_disturbance(seed):
    """Toy closed loop shaped like the position subsystem's e2 equation.

    e_dot = -k e + (D - D_hat(e)), with the observer fed x = e and updated with e. Without
    adaptation e settles at D / k; with the paper's laws D_hat converges to D and e to 0;
    with the laws' sign flipped the loop diverges.
    """
    d_true = np.array([0.8, -0.5, 1.2])
    k, dt, ticks = 2.0, 1e-3, 10000

    def run(sign, adapt=True):
        obs = RNNObserver(RNNConfig(neurons=5, seed=seed))
        e = np.zeros(3)
        for _ in range(ticks):
            d_hat = obs.estimate(e)
            obs.update(sign * e, dt, adapt=adapt)
            e = e + dt * (-k * e + d_true - d_hat)
            if not np.all(np.abs(e) < 1e3):
                break
        return e, d_hat, obs

    frozen_e, frozen_d, _ = run(+1.0, adapt=False)
    assert np.linalg.norm(d_true - frozen_d) > 1.0  # the initial weights do not know D
    e, d_hat, obs = run(+1.0)
    assert np.linalg.norm(d_true - d_hat) < 2e-3 * np.linalg.norm(d_true)
    assert np.linalg.norm(e) < 1e-3 * np.linalg.norm(frozen_e)
    assert obs.max_abs_weight() < 10.0
    wrong_e, _, _ = run(-1.0)
    assert np.linalg.norm(wrong_e) > 100.0 * np.linalg.norm(frozen_e)


def test_zero_output_init_gives_a_zero_first_estimate_and_keeps_the_rest_random():
    """zero_output_init starts v at zero (no tilt kick on engagement); c and w stay seeded."""
    cfg = RNNConfig(neurons=5, seed=3, zero_output_init=True)
    observer = RNNObserver(cfg)
    paper = RNNObserver(RNNConfig(neurons=5, seed=3))
    assert np.array_equal(observer.v, np.zeros((5, 3)))
    assert np.array_equal(observer.c, paper.c) and np.array_equal(observer.w, paper.w)
    assert np.array_equal(observer.estimate(np.array([0.3, -0.2, 0.1])), np.zeros(3))
    assert np.abs(paper.estimate(np.array([0.3, -0.2, 0.1]))).max() > 1e-3
