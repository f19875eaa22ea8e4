"""The residual-trained observer: the measured residual, its update laws and what it learns.

The residual (control/residual.py) is checked against a hover whose answer is known; the
observer's split update (the network on its prediction error, Delta on e2) against both
backends; and the law (control/backstepping.py, ``training='residual'``) in a closed loop on a
point mass with a known velocity-dependent force, which it must learn within a stated time
while the paper's error-trained observer cannot represent it.
"""

import math

import numpy as np
import pytest

from quadrnn_ros.common.params import load_vehicle
from quadrnn_ros.common.rotations import euler_to_matrix, thrust_direction
from quadrnn_ros.control import envelope
from quadrnn_ros.control.attitude_lag import gain_scale
from quadrnn_ros.control.backstepping import PositionBackstepping
from quadrnn_ros.control.residual import ResidualAcceleration
from quadrnn_ros.control.rnn import BACKENDS, RNNConfig, RNNObserver
from quadrnn_ros.control.supervisor import OffboardSupervisor, SupervisorConfig
from quadrnn_ros.control.supervisor_config import REAL_DRONE_GAINS, REAL_DRONE_RNN
from quadrnn_ros.control.supervisor_io import Sample

G = 9.81


def test_a_still_hover_leaning_into_the_wind_reads_the_wind_it_holds_against():
    # Still (zero acceleration), tilted: the specific force is R^T (0, 0, g), and the wind it
    # holds against is -g b3_xy / b3_z (what the warm start reads from the same hover).
    roll, pitch, yaw = 0.05, -0.08, 0.7
    force = euler_to_matrix(roll, pitch, yaw).T @ np.array([0.0, 0.0, G])
    measure = ResidualAcceleration(mass=2.0, damping=(0.0, 0.0, 0.0))
    residual = measure.measure(1.0, Sample(force, 0.99), (roll, pitch, yaw), np.zeros(3), 0.1)
    b3 = np.asarray(thrust_direction(roll, pitch, yaw))
    np.testing.assert_allclose(residual[:2], -G * b3[:2] / b3[2], rtol=1e-12)
    assert math.isnan(residual[2])


def test_the_modelled_damping_is_added_back():
    # Level flight at 2 m/s through still air with a drag the model knows: nothing to learn.
    mass, rho = 2.0, 0.5
    velocity = np.array([2.0, 0.0, 0.0])
    force = np.array([-rho * 2.0 / mass, 0.0, G])
    measure = ResidualAcceleration(mass, (rho, rho, rho))
    residual = measure.measure(0.0, Sample(force, 0.0), (0.0, 0.0, 0.0), velocity, 0.1)
    np.testing.assert_allclose(residual[:2], 0.0, atol=1e-12)


@pytest.mark.parametrize('sample, why', [
    (None, 'no sample'),
    (Sample(np.array([0.1, 0.0, G]), 0.5), 'older than the timeout'),
    (Sample(np.array([math.nan, 0.0, G]), 1.0), 'not finite'),
    (Sample(np.array([0.1, G]), 1.0), 'not three axes'),
])
def test_an_unusable_sample_gives_no_residual(sample, why):
    measure = ResidualAcceleration(2.0, (0.0, 0.0, 0.0))
    assert measure.measure(1.0, sample, (0.0, 0.0, 0.0), np.zeros(3), 0.1) is None, why


def test_each_sample_is_used_once():
    measure = ResidualAcceleration(2.0, (0.0, 0.0, 0.0))
    sample = Sample(np.array([0.1, 0.0, G]), 1.0)
    assert measure.measure(1.0, sample, (0.0, 0.0, 0.0), np.zeros(3), 0.1) is not None
    assert measure.measure(1.02, sample, (0.0, 0.0, 0.0), np.zeros(3), 0.1) is None
    assert measure.samples_used == 1


@pytest.mark.parametrize('backend', BACKENDS)
def test_delta_follows_its_own_error_and_the_network_its_own(backend):
    config = RNNConfig(eta_v=2.0, eta_delta=0.5, zero_output_init=True, seed=3)
    split, joint = RNNObserver(config, backend), RNNObserver(config, backend)
    rng = np.random.default_rng(0)
    delta = np.zeros(3)
    for _ in range(200):
        x, error, tracking = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        split.estimate(x)
        split.update(error, 0.02, delta_error=tracking)
        joint.estimate(x)
        joint.update(error, 0.02)
        delta += 0.02 * 0.5 * tracking
    # The network's weights are the same as with the joint law; only Delta differs.
    np.testing.assert_allclose(split.v, joint.v, atol=1e-12)
    np.testing.assert_allclose(split.c, joint.c, atol=1e-12)
    np.testing.assert_allclose(split.delta, delta, atol=1e-12)
    assert not np.allclose(joint.delta, delta)


def test_frozen_adaptation_freezes_delta_too():
    observer = RNNObserver(RNNConfig(eta_delta=1.0))
    observer.estimate(np.ones(3))
    observer.update(np.ones(3), 0.02, adapt=False, delta_error=np.ones(3))
    np.testing.assert_array_equal(observer.delta, np.zeros(3))


def _drag(velocity):
    """Return the known force per unit mass [m/s^2]: wind (0.3, -0.2), linear drag 0.4 1/s."""
    return np.array([0.3 - 0.4 * velocity[0], -0.2 - 0.4 * velocity[1], 0.0])


def _fly_point_mass(training, seconds=20.0, noise=0.3, seed=0):
    """Fly a point mass (exact thrust vector) on a 1 m circle at 0.8 rad/s; return errors."""
    nominal = load_vehicle('m100')
    observer = RNNObserver(REAL_DRONE_RNN if training == 'residual'
                           else RNNConfig(eta_v=0.3, eta_delta=0.3, delta_bound=3.0,
                                          zero_output_init=True))
    law = PositionBackstepping(nominal, REAL_DRONE_GAINS, observer=observer, training=training)
    rng = np.random.default_rng(seed)
    dt, w = 0.02, 0.8
    position, velocity = np.array([1.0, 0.0, 1.0]), np.array([0.0, w, 0.0])
    rows = []
    for k in range(int(seconds / dt)):
        t = k * dt
        ref = (np.array([math.cos(w * t), math.sin(w * t), 1.0]),
               np.array([-w * math.sin(w * t), w * math.cos(w * t), 0.0]),
               np.array([-w * w * math.cos(w * t), -w * w * math.sin(w * t), 0.0]))
        force = _drag(velocity)
        measured = force + noise * rng.normal(size=3)
        measured[2] = math.nan
        cmd = law.update(dt if k else 0.0, position, velocity, *ref, 0.0, residual=measured)
        rho = np.array(nominal.damping_translational) / nominal.mass
        accel = cmd.u_p / nominal.mass - rho * velocity + np.array([0.0, 0.0, -G]) + force
        velocity = velocity + dt * accel
        position = position + dt * velocity
        rows.append((t, *(cmd.d_hat + cmd.delta - force)[:2], *(position - ref[0])[:2]))
    return np.array(rows)


def test_the_residual_observer_learns_a_velocity_dependent_force_within_five_seconds():
    rows = _fly_point_mass('residual')
    late = rows[rows[:, 0] >= 5.0]
    # From 5 s on its compensation is within 0.15 m/s^2 RMS of the force (the force swings
    # by 0.32 m/s^2 around the circle and starts at 0.55; the accelerometer noise is 0.3
    # m/s^2 white) and the paper's error-trained observer is further off.
    compensation = np.sqrt(np.mean(late[:, 1:3] ** 2))
    assert compensation < 0.15
    paper = _fly_point_mass('error')
    paper_late = paper[paper[:, 0] >= 5.0]
    assert compensation < 0.8 * np.sqrt(np.mean(paper_late[:, 1:3] ** 2))
    # And it tracks the circle at least twice as well.
    assert np.abs(late[:, 3:5]).max() < 0.5 * np.abs(paper_late[:, 3:5]).max()


@pytest.mark.parametrize('maximum', [1.0, 1.25, 2.5])
def test_the_gain_schedule_never_leaves_its_bounds_or_the_validated_gains(maximum):
    k1_low, k1_high = envelope.VALIDATED['k1']
    k2_low, k2_high = envelope.VALIDATED['k2']
    for lag in np.concatenate([np.geomspace(1e-3, 2.0, 200), [0.0, -1.0, math.nan, math.inf]]):
        scale = gain_scale(float(lag), 0.36, maximum)
        assert 1.0 <= scale <= maximum
        for k1 in REAL_DRONE_GAINS.k1[:2]:
            assert k1_low <= k1 * scale <= k1_high
        for k2 in REAL_DRONE_GAINS.k2[:2]:
            assert k2_low <= k2 * scale <= k2_high


def test_the_default_supervisor_trains_on_the_residual_and_leads_by_the_measured_lag():
    nominal = load_vehicle('m100')
    supervisor = OffboardSupervisor(nominal, SupervisorConfig())
    assert supervisor.law.training == 'residual'
    assert supervisor.residual is not None and supervisor.reference_lead is not None
    assert supervisor.reference_lead.rate == 0.0     # not learnt: set from the measured lag
    paper = OffboardSupervisor(nominal, SupervisorConfig(observer_training='error'))
    assert paper.residual is None and paper.reference_lead.rate > 0.0
    for kind in ('classical', 'pid'):
        assert OffboardSupervisor(nominal, SupervisorConfig(controller=kind)).residual is None


def test_an_unknown_training_is_refused_with_its_name():
    with pytest.raises(ValueError, match='observer_training'):
        SupervisorConfig(observer_training='imu')
    with pytest.raises(ValueError, match='training'):
        PositionBackstepping(load_vehicle('m100'), training='imu')
