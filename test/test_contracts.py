"""Contract tests (rotorpy style): every implementation of each kind of part, one contract.

* Controllers: every concrete :class:`~quadrnn_ros.control.contract.Controller` that
  ``scenarios.CONTROLLERS`` can build. ``update(t, State, Reference)`` returns a ControlOutput
  with a finite u (4,) within the limits, the desired yaw equal to the reference yaw, does
  not modify its inputs, refuses non-finite inputs with a ValueError naming the field
  (without corrupting its internal state), and ``reset()`` makes it repeat itself exactly.
* Trajectories: every :class:`~quadrnn_ros.common.trajectory.Trajectory`; ``sample(t)`` is a
  pure function of t returning a valid Reference.
* Vehicle parameter files: every ``config/vehicle_*.yaml`` loads and can hover.
"""

import glob
import importlib
import importlib.util
import math
import os
import types

import numpy as np
import pytest

from quadrnn_ros.common import trajectory
from quadrnn_ros.common.params import config_dir, load_vehicle, VehicleParams
from quadrnn_ros.common.state import State
from quadrnn_ros.common.trajectory import Reference
from quadrnn_ros.control import backstepping as control
from quadrnn_ros.control.contract import Controller, ControlOutput, Limits, validate_inputs
from quadrnn_ros.tools import scenarios

SCENARIOS = [scenarios.LEMNISCATE, scenarios.REGULATION]
TICK = 1e-3  # s, control period of the contract runs


def _import_controller_modules():
    """Import every core module that may define a Controller; a broken one fails loudly."""
    for name in ('quadrnn_ros.control.backstepping', 'quadrnn_ros.control.pid'):
        if importlib.util.find_spec(name) is not None:
            importlib.import_module(name)  # an ImportError here is a test failure


def _concrete_subclasses(base):
    found, todo = set(), [base]
    while todo:
        cls = todo.pop()
        for sub in cls.__subclasses__():
            todo.append(sub)
            if not getattr(sub, '__abstractmethods__', None) \
                    and sub.__module__.startswith('quadrnn_ros.'):
                found.add(sub)
    return found


def _limits(scenario):
    """Return the limits that build_controller gives every controller of ``scenario``."""
    plant = load_vehicle(scenario.vehicle)
    f = scenario.model_error
    limits = Limits.for_vehicle(plant.scaled(f, f, f), tilt_max=scenario.tilt_max)
    return limits


def _inputs(scenario, ticks=60):
    """Return a deterministic list of (t, State, Reference) near the scenario's reference."""
    traj = trajectory.make_trajectory(scenario.trajectory)
    rng = np.random.default_rng(7)
    out = []
    for k in range(ticks):
        t = 6.0 + k * TICK
        ref = traj.sample(t)
        state = State(ref.position + rng.normal(0.0, 0.3, 3),
                      ref.velocity + rng.normal(0.0, 0.3, 3),
                      np.array([0.05, -0.08, ref.yaw + 0.3]) + rng.normal(0.0, 0.02, 3),
                      rng.normal(0.0, 0.2, 3))
        out.append((t, state, ref))
    return out


def _signature(out):
    return (tuple(np.asarray(out.u, dtype=float).tolist()), out.roll, out.pitch, out.yaw)


def test_every_controller_implementation_is_reachable_from_scenarios():
    _import_controller_modules()
    implementations = _concrete_subclasses(Controller)
    assert control.BacksteppingController in implementations
    built = {type(scenarios.build_controller(kind, scenarios.LEMNISCATE))
             for kind in scenarios.CONTROLLERS}
    missing = implementations - built
    assert not missing, f'Controller implementations not in scenarios.CONTROLLERS: {missing}'
    assert {'rnn', 'classical', 'pid'} <= set(scenarios.CONTROLLERS)


def test_pid_module_exists_and_imports():
    """Issue 2 asks for the cascaded PID baseline; CONTROLLERS lists it."""
    assert importlib.util.find_spec('quadrnn_ros.control.pid') is not None
    pid = importlib.import_module('quadrnn_ros.control.pid')
    assert issubclass(pid.CascadedPID, Controller)


def test_unknown_controller_kind_is_refused():
    with pytest.raises(ValueError, match='controller'):
        scenarios.build_controller('lqr', scenarios.LEMNISCATE)


@pytest.mark.parametrize('scenario', SCENARIOS, ids=lambda s: s.name)
@pytest.mark.parametrize('kind', scenarios.CONTROLLERS)
def test_update_returns_a_valid_control_output(kind, scenario):
    ctrl = scenarios.build_controller(kind, scenario)
    assert isinstance(ctrl, Controller)
    limits = _limits(scenario)
    for t, state, ref in _inputs(scenario):
        out = ctrl.update(t, state, ref)
        assert isinstance(out, ControlOutput)
        u = np.asarray(out.u)
        assert u.shape == (4,) and u.dtype == float
        assert np.all(np.isfinite(u))
        assert limits.thrust_min * (1 - 1e-9) <= u[0] <= limits.thrust_max * (1 + 1e-9)
        if scenario.rotor_limits:
            assert np.all(np.abs(u[1:]) <= np.array(limits.torque_max) * (1 + 1e-9))
        for angle in (out.roll, out.pitch, out.yaw):
            assert isinstance(angle, float) and math.isfinite(angle)
        tilt = math.acos(min(1.0, math.cos(out.roll) * math.cos(out.pitch)))
        assert tilt <= limits.tilt_max + 1e-9
        assert isinstance(out.info, dict)
    assert math.isfinite(ctrl.weights_max_abs()) and ctrl.weights_max_abs() >= 0.0


@pytest.mark.parametrize('kind', scenarios.CONTROLLERS)
def test_output_yaw_is_the_reference_yaw(kind):
    """ControlOutput.yaw is the desired yaw, not the measured one.

    It is what a DJI angle setpoint sends: with the vehicle at yaw 0 and the reference at
    0.5 rad it must be 0.5.
    """
    ctrl = scenarios.build_controller(kind, scenarios.LEMNISCATE)
    state = State.hover((0.0, 0.0, 2.0), yaw=0.0)
    ref = Reference(np.array([0.0, 0.0, 2.0]), np.zeros(3), np.zeros(3), np.zeros(3), 0.5)
    for k in range(3):
        out = ctrl.update(k * TICK, state, ref)
        assert out.yaw == pytest.approx(0.5), f'{kind}: ControlOutput.yaw = {out.yaw}'
        assert out.u[3] > 0.0  # yaw torque towards the reference (counter-clockwise)


@pytest.mark.parametrize('kind', scenarios.CONTROLLERS)
def test_reset_restores_identical_outputs(kind):
    scenario = scenarios.LEMNISCATE
    ctrl = scenarios.build_controller(kind, scenario)
    fresh = scenarios.build_controller(kind, scenario)
    inputs = _inputs(scenario)
    first = [_signature(ctrl.update(t, s, r)) for t, s, r in inputs]
    assert len(set(first)) > 1  # the internal state did evolve
    assert [_signature(fresh.update(t, s, r)) for t, s, r in inputs] == first
    ctrl.reset()
    assert [_signature(ctrl.update(t, s, r)) for t, s, r in inputs] == first


@pytest.mark.parametrize('kind', scenarios.CONTROLLERS)
def test_update_does_not_modify_its_inputs(kind):
    ctrl = scenarios.build_controller(kind, scenarios.LEMNISCATE)
    for t, state, ref in _inputs(scenarios.LEMNISCATE, ticks=10):
        before = state.to_vector().copy()
        ref_before = [getattr(ref, f).copy() for f in ('position', 'velocity', 'acceleration')]
        ctrl.update(t, state, ref)
        assert np.array_equal(state.to_vector(), before)
        for old, name in zip(ref_before, ('position', 'velocity', 'acceleration')):
            assert np.array_equal(getattr(ref, name), old)


def _bad_inputs(t, state, ref):
    """(field named in the error, t, state, ref) with one non-finite entry each."""
    cases = []
    for name in ('position', 'velocity', 'euler', 'euler_rate'):
        bad = State(state.position.copy(), state.velocity.copy(), state.euler.copy(),
                    state.euler_rate.copy())
        value = getattr(bad, name)
        value[0] = math.nan
        cases.append((f'state.{name}', t, bad, ref))
    fields = {f: getattr(ref, f) for f in ('position', 'velocity', 'acceleration', 'jerk',
                                           'yaw', 'yaw_rate', 'yaw_acceleration')}
    for name in ('position', 'velocity', 'acceleration'):
        vector = np.array(fields[name], dtype=float)
        vector[2] = math.inf
        duck = types.SimpleNamespace(**{**fields, name: vector})
        cases.append((f'ref.{name}', t, state, duck))
    cases.append(('ref.yaw', t, state, types.SimpleNamespace(**{**fields, 'yaw': math.nan})))
    cases.append(('t', math.nan, state, ref))
    return cases


@pytest.mark.parametrize('kind', scenarios.CONTROLLERS)
def test_non_finite_inputs_are_refused_and_do_not_corrupt_the_controller(kind):
    scenario = scenarios.LEMNISCATE
    inputs = _inputs(scenario, ticks=20)
    ctrl = scenarios.build_controller(kind, scenario)
    clean = scenarios.build_controller(kind, scenario)
    for k, (t, state, ref) in enumerate(inputs):
        if k == 5:
            for field, bt, bs, br in _bad_inputs(t, state, ref):
                with pytest.raises(ValueError, match=field.replace('.', r'\.')):
                    ctrl.update(bt, bs, br)
        assert _signature(ctrl.update(t, state, ref)) == _signature(clean.update(t, state, ref))


# -- trajectories --------------------------------------------------------------------------

TRAJECTORIES = {
    trajectory.Hover: lambda: trajectory.Hover((1.0, -2.0, 3.0), yaw=0.5),
    trajectory.Lemniscate: lambda: trajectory.Lemniscate(amplitude=2.0, period=20.0,
                                                         altitude=2.0, start_time=1.0,
                                                         ramp_time=5.0),
    trajectory.Circle: lambda: trajectory.Circle(radius=1.5, period=8.0, altitude=2.0,
                                                 start_time=1.0, ramp_time=5.0,
                                                 heading='path'),
}


def test_every_trajectory_implementation_is_covered():
    assert _concrete_subclasses(trajectory.Trajectory) == set(TRAJECTORIES)


@pytest.mark.parametrize('cls', list(TRAJECTORIES), ids=lambda c: c.__name__)
def test_trajectory_sample_is_a_valid_pure_reference(cls):
    traj = TRAJECTORIES[cls]()
    state = State.hover()
    for t in np.concatenate([[-5.0, 0.0], np.linspace(0.5, 60.0, 37), [1e4]]):
        ref = traj.sample(float(t))
        assert isinstance(ref, Reference)
        for name in ('position', 'velocity', 'acceleration', 'jerk'):
            value = getattr(ref, name)
            assert value.shape == (3,) and np.all(np.isfinite(value))
            assert not value.flags.writeable
        for name in ('yaw', 'yaw_rate', 'yaw_acceleration'):
            assert math.isfinite(getattr(ref, name))
        validate_inputs(float(t), state, ref)
        again = traj.sample(float(t))
        for name in ('position', 'velocity', 'acceleration', 'jerk'):
            assert np.array_equal(getattr(ref, name), getattr(again, name))
        assert ref.yaw == again.yaw
    assert traj.duration is None or traj.duration >= 0.0
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError):
            traj.sample(bad)


@pytest.mark.parametrize('scenario', SCENARIOS, ids=lambda s: s.name)
def test_scenario_trajectories_build(scenario):
    traj = trajectory.make_trajectory(scenario.trajectory)
    assert type(traj) in TRAJECTORIES


# -- vehicle parameter files ---------------------------------------------------------------

VEHICLE_FILES = sorted(glob.glob(os.path.join(config_dir(), 'vehicle_*.yaml')))


def test_the_shipped_vehicle_files_are_found():
    names = {os.path.basename(p) for p in VEHICLE_FILES}
    assert {'vehicle_m100.yaml', 'vehicle_literature.yaml'} <= names


@pytest.mark.parametrize('path', VEHICLE_FILES, ids=os.path.basename)
def test_every_vehicle_file_loads_and_can_hover(path):
    params = load_vehicle(path)
    assert isinstance(params, VehicleParams)
    assert params.name and params.source
    assert params.hover_thrust < 0.8 * params.max_thrust
    hover_speed = math.sqrt(params.hover_thrust / (4.0 * params.thrust_coefficient))
    assert params.rotor_speed_min < hover_speed < params.rotor_speed_max
    limits = Limits.for_vehicle(params)
    assert limits.thrust_min < params.hover_thrust < limits.thrust_max
    assert VehicleParams.from_dict(params.to_dict()) == params
