"""The RNN observer's two backends: the compiled kernel against the numpy reference.

``test_rnn.py`` runs every law and safeguard test on each backend; here the kernel is
checked to be built and to agree with numpy tick by tick, and backend selection is tested.
"""

import math

import numpy as np
import pytest

from quadrnn_ros.control import rnn
from quadrnn_ros.control.rnn import RNNConfig, RNNObserver


def test_the_compiled_kernel_is_built_and_is_the_default():
    """setup.py builds _rnn_kernel.c (optional only for machines without a C compiler)."""
    assert rnn.BACKENDS == ('c', 'numpy'), (
        'quadrnn_ros.control._rnn_kernel is missing: reinstall with a C compiler and the Python '
        'headers (make venv), or the observer runs ~5x slower in numpy')
    assert rnn.DEFAULT_BACKEND == 'c' and RNNObserver().backend == 'c'


def test_an_unknown_backend_is_refused():
    with pytest.raises(ValueError, match='backend'):
        RNNObserver(backend='fortran')


def test_assigning_a_weight_of_the_wrong_shape_is_refused():
    obs = RNNObserver(RNNConfig(neurons=4))
    with pytest.raises(ValueError, match='b must have shape'):
        obs.b = np.ones((3, 3))
    obs.b = np.full((4, 3), 1.5)  # the right shape is copied into the observer
    assert np.all(obs.b == 1.5)


@pytest.mark.parametrize('neurons', [1, 5, 20])
@pytest.mark.parametrize('safeguards', ['paper', 'sigma_and_projection'])
def test_compiled_kernel_matches_numpy_tick_by_tick(neurons, safeguards):
    """The same 400 ticks on both backends: every array equal to rounding (1e-12) each tick.

    Large rates and errors make the projection and the width floor act, adaptation is
    switched off on some ticks and dt is zero on others, so every branch of the kernel
    runs; the run checks that each safeguard was really reached.
    """
    if 'c' not in rnn.BACKENDS:
        pytest.fail('the compiled kernel is not built')
    extra = {} if safeguards == 'paper' else {
        'sigma': 0.05, 'weight_bound': 2.5, 'delta_bound': 1.0}
    cfg = RNNConfig(neurons=neurons, eta_v=40.0, eta_b=30.0, eta_c=30.0, eta_w=30.0,
                    eta_delta=20.0, b_init=0.4, b_min=0.3, seed=neurons, **extra)
    fast, slow = RNNObserver(cfg, backend='c'), RNNObserver(cfg, backend='numpy')
    rng = np.random.default_rng(neurons)
    floor_hit = bound_hit = False
    for tick in range(400):
        x = rng.uniform(-2.0, 2.0, size=3)
        e = rng.uniform(-2.0, 2.0, size=3) + (1.0, 0.0, 0.0)  # a bias: Delta drifts
        dt = 0.0 if tick % 37 == 0 else 0.01
        adapt = tick % 11 != 0
        np.testing.assert_allclose(fast.estimate(x), slow.estimate(x), rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_allclose(fast.update(e, dt, adapt), slow.update(e, dt, adapt),
                                   rtol=1e-12, atol=1e-12)
        for name in ('v', 'b', 'c', 'w', 'delta', 'exh'):
            np.testing.assert_allclose(getattr(fast, name), getattr(slow, name),
                                       rtol=1e-12, atol=1e-12, err_msg=f'{name}, tick {tick}')
            # Start the next tick from the same state: rounding must not compound.
            setattr(slow, name, getattr(fast, name))
        floor_hit |= bool((fast.b == cfg.b_min).any())
        bound_hit |= fast.max_abs_weight() == cfg.weight_bound
    assert floor_hit, 'the width floor was never reached: the run does not test it'
    assert bound_hit == math.isfinite(cfg.weight_bound)


def test_both_backends_let_a_nan_error_through_to_the_weights():
    """Neither backend hides a NaN by clipping it (the controller refuses NaN before)."""
    cfg = RNNConfig(neurons=3, weight_bound=5.0)
    for backend in rnn.BACKENDS:
        obs = RNNObserver(cfg, backend=backend)
        obs.estimate(np.array([0.1, 0.2, 0.3]))
        obs.update(np.array([math.nan, 0.0, 0.0]), 0.01)
        assert math.isnan(obs.delta[0]) and np.isnan(obs.v).any(), backend
